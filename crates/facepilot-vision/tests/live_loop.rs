//! The real-time loop, run directly: a scripted synthetic face through the shipped model, the
//! link and the simulator's server on a loopback port, with and without something steering
//! the actor.

use std::path::PathBuf;
use std::time::Duration;

use facepilot_data::actor::Script;
use facepilot_protocol::bindings::Profile;
use facepilot_protocol::message::RobotState;
use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{Client, ClientConfig, Command};
use facepilot_sim::{Arena, World};
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{FaceMode, LoopOptions, Pace, Pipeline, SessionLog, Steer, run_loop, wait_connected};

fn model_dir() -> PathBuf {
    let here = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    here.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR"))).join("../../models/default")
}

/// Runs the loop over `script` (for `seconds` of frames) against a fresh simulator.
fn session(script: &str, seconds: f32, pilot: Option<Box<dyn Steer>>) -> (SessionLog, Option<RobotState>) {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let names = vec!["r0".to_string()];
    let mut sc = ServerConfig::new(names.clone());
    sc.port = 0;
    let world = World::new(Arena::with_course("gates").unwrap(), &names);
    let sim = rt.block_on(facepilot_sim::server::start(world, sc)).unwrap();
    let _guard = rt.enter();
    let (config, net) = facepilot_model::folder::load(&model_dir()).unwrap();
    let mut pipeline = Pipeline::new(config, &net, &Profile::default(), FaceMode::Truth).unwrap();
    let script = Script::parse(script).unwrap();
    let mut source = SyntheticSource::new(90_002, 7, &script, seconds, 160, Pace::Fast);
    let mut cc = ClientConfig::new(format!("127.0.0.1:{}", sim.server.ports[0].tcp), "live-test", "r0");
    cc.subscribe = true;
    let mut client = Client::start(cc);
    wait_connected(&mut client, Duration::from_secs(5)).unwrap();
    let opts = LoopOptions {
        duration_s: None,
        print: false,
        record: None,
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
    let (log, state) = session("1.0 mouth_open\n2.6 smile\n", 4.5, None);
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
    let (log, state) = session("", 20.0, Some(Box::new(ArmThenStop { asked: false })));
    let sent: Vec<Command> = log.sent.iter().map(|s| s.command).collect();
    assert_eq!(sent, [Command::Arm], "{:?}", log.sent);
    assert!(state.is_some_and(|s| s.armed));
    assert!(log.frame_times.len() < 20 * 30 / 2, "{} frames: the loop went on after done", log.frame_times.len());
}
