//! The real-time loop, run directly: a scripted synthetic face through the shipped model, the
//! link and the simulator's server on a loopback port, with and without something steering
//! the actor.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Duration;

use facepilot_data::actor::Script;
use facepilot_protocol::bindings::Profile;
use facepilot_protocol::message::RobotState;
use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{Client, ClientConfig, Command};
use facepilot_sim::{Arena, World};
use facepilot_vision::mcap_topics::{self as topics, EventInfo};
use facepilot_vision::replay::ReplaySource;
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{
    Event, FaceMode, FrameSource, LoopOptions, Pace, Pipeline, SessionLog, Steer, run_loop, wait_connected,
};

fn model_dir() -> PathBuf {
    let here = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    here.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR"))).join("../../models/default")
}

fn pipeline() -> Pipeline {
    let (config, net) = facepilot_model::folder::load(&model_dir()).unwrap();
    Pipeline::new(config, &net, &Profile::default(), FaceMode::Truth).unwrap()
}

/// Runs the loop over `script` (for `seconds` of frames) against a fresh simulator, recording
/// the session to `record` if given.
fn session(
    script: &str,
    seconds: f32,
    pilot: Option<Box<dyn Steer>>,
    record: Option<&Path>,
) -> (SessionLog, Option<RobotState>) {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let names = vec!["r0".to_string()];
    let mut sc = ServerConfig::new(names.clone());
    sc.port = 0;
    let world = World::new(Arena::with_course("gates").unwrap(), &names);
    let sim = rt.block_on(facepilot_sim::server::start(world, sc)).unwrap();
    let _guard = rt.enter();
    let mut pipeline = pipeline();
    let script = Script::parse(script).unwrap();
    let mut source = SyntheticSource::new(90_002, 7, &script, seconds, 160, Pace::Fast);
    let mut cc = ClientConfig::new(format!("127.0.0.1:{}", sim.server.ports[0].tcp), "live-test", "r0");
    cc.subscribe = true;
    let mut client = Client::start(cc);
    wait_connected(&mut client, Duration::from_secs(5)).unwrap();
    let opts = LoopOptions {
        duration_s: None,
        print: false,
        record,
        record_format: Default::default(),
        trace: None,
        pilot,
        monitor: None,
        stop_button: None,
    };
    let out = run_loop(&mut source, &mut pipeline, &mut client, opts).unwrap();
    client.shutdown();
    let _ = rt.block_on(sim.shutdown());
    out
}

#[test]
fn scripted_gestures_become_executed_commands() {
    let (log, state) = session("1.0 mouth_open\n2.6 smile\n", 4.5, None, None);
    let sent: Vec<Command> = log.sent.iter().map(|s| s.command).collect();
    assert_eq!(sent, [Command::Arm, Command::Forward], "{:?}", log.sent);
    for s in &log.sent {
        let ack = log.acks.get(&s.seq).unwrap_or_else(|| panic!("seq {} never acked", s.seq));
        assert!(!ack.refused, "{:?} refused", s.command);
        assert!(ack.round_trip_us > 0, "{s:?} {ack:?}");
    }
    assert_eq!(log.frame_times.len(), 135, "4.5 s at 30 FPS");
    assert_eq!(log.processing_us.len(), log.frame_times.len());
    let state = state.expect("the robot's state came back");
    assert!(state.armed && !state.stopped, "{state:?}");
}

/// Arms the robot through the actor, then says it is done.
struct ArmThenStop {
    asked: bool,
}

impl Steer for ArmThenStop {
    fn decide(&mut self, state: &RobotState) -> Option<&'static str> {
        if state.armed || self.asked {
            return None;
        }
        self.asked = true;
        Some("mouth_open")
    }

    fn done(&self) -> bool {
        self.asked
    }
}

#[test]
fn a_steer_drives_the_actor_and_ends_the_session_once_done() {
    // No script: every gesture comes from the steer, and the session stops long before 20 s.
    let (log, state) = session("", 20.0, Some(Box::new(ArmThenStop { asked: false })), None);
    let sent: Vec<Command> = log.sent.iter().map(|s| s.command).collect();
    assert_eq!(sent, [Command::Arm], "{:?}", log.sent);
    assert!(state.is_some_and(|s| s.armed));
    assert!(log.frame_times.len() < 20 * 30 / 2, "{} frames: the loop went on after done", log.frame_times.len());
}

#[test]
fn a_recorded_session_holds_every_channel_and_replays_to_the_same_events() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.mcap");
    let (log, _) = session("1.0 mouth_open\n2.6 smile\n", 4.5, None, Some(&path));
    let live: Vec<(u64, String)> = log.sent.iter().map(|s| (s.frame, s.gesture.clone().unwrap_or_default())).collect();
    assert_eq!(live.len(), 2, "{:?}", log.sent);
    // Read by the mcap crate alone: every frame, what the recognizer, the link and the robot did.
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut events = Vec::new();
    for m in mcap::io::MessageReader::new(BufReader::new(File::open(&path).unwrap())) {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == topics::EVENTS {
            let e: EventInfo = serde_json::from_slice(&m.data).unwrap();
            events.push((e.frame, e.gesture.unwrap_or_default()));
        }
    }
    for t in [topics::CAMERA, topics::FRAME, topics::ACTOR, topics::FACE, topics::ANNOTATIONS] {
        assert_eq!(counts.get(t), Some(&135), "{t}: {counts:?}");
    }
    assert_eq!(counts.get(topics::COMMANDS), Some(&2), "{counts:?}");
    assert!(counts.get(topics::ACKS).is_some_and(|&n| n >= 2), "{counts:?}");
    assert!(counts.get(topics::ROBOT).is_some_and(|&n| n >= 2), "{counts:?}");
    assert!(counts.get(topics::PROBABILITIES).is_some_and(|&n| n > 100), "{counts:?}");
    assert_eq!(events, live);
    // Played back through a fresh recognizer: the same events on the same frames.
    let mut replay = ReplaySource::open(&path, Pace::Fast).unwrap();
    let mut recognizer = pipeline();
    let mut replayed = Vec::new();
    let mut frames = 0;
    while let Some(f) = replay.next_frame().unwrap() {
        frames += 1;
        assert!(f.truth.is_some(), "frame {}: the actor's ground truth is lost", f.index);
        let mut out = recognizer.process(&f);
        for e in &out.events {
            if let Event::Gesture { gesture, frame, .. } = e {
                replayed.push((*frame, gesture.clone()));
            }
        }
        recognizer.frame_done(&f, &mut out);
    }
    assert_eq!((frames, replayed), (135, live));
    // Cut in the middle (a crash): the frames before the cut, then an error saying so.
    let cut = dir.path().join("cut.mcap");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut replay = ReplaySource::open(&cut, Pace::Fast).unwrap();
    let mut n = 0;
    let err = loop {
        match replay.next_frame() {
            Ok(Some(_)) => n += 1,
            Ok(None) => panic!("a cut file ended cleanly after {n} frames"),
            Err(e) => break e.to_string(),
        }
    };
    assert!((20..135).contains(&n), "{n} frames before the cut");
    assert!(err.contains("truncated") && err.contains(&format!("after {n} frames")), "{err}");
}
