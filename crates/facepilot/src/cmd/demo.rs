//! `facepilot demo`: the whole system in one process with no set-up — the simulator on a
//! loopback port, the synthetic actor (a pilot choosing gestures from what the robot does, or
//! a fixed `--script`), the face detector/tracker, the streaming recognizer, the link — ending
//! with a summary (and `--json FILE`).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_data::actor::Script;
use facepilot_demo::{Pilot, Summary, summarise};
use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{Client, ClientConfig, CommandLink};
use facepilot_sim::{Arena, World, server::start};
use facepilot_vision::recorder::ImageFormat;
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{FaceMode, FrameSource, LoopOptions, Monitor, Pace, Pipeline, Steer, run_loop, wait_connected};

use super::runtime;
use super::window::WindowArgs;

/// Which face boxes the recognizer uses.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum FaceArg {
    /// The face front end a camera user gets: BlazeFace on every frame, the tracked face, the
    /// crop from its eyes and mouth.
    Detector,
    /// The synthetic frames' true face box (for tests that need the exact training framing).
    Truth,
}

/// Arguments of `facepilot demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// No window, even when there is a display: the printed log is the demo.
    #[arg(long)]
    headless: bool,
    /// Stop after this many seconds (default: when the course is done, at most 180 s).
    #[arg(long)]
    duration: Option<f64>,
    /// A fixed script (`<seconds> <gesture>` per line) instead of the pilot.
    #[arg(long)]
    script: Option<PathBuf>,
    /// Write the summary here as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Only the summary.
    #[arg(long, short)]
    quiet: bool,
    /// The model folder.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// A bindings profile (TOML); default: the model folder's profile.toml if it has one (an
    /// enrollment writes it), else DESIGN §2.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Seconds of calibration on the user's resting face first: gestures that face already
    /// scores get a higher threshold for the session, or are switched off (0: none). The
    /// actor keeps a neutral face meanwhile: a --script starts that much later.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, value_parser = super::seconds, allow_negative_numbers = true)]
    calibrate: f64,
    /// Face boxes from the detector or the synthetic ground truth.
    #[arg(long, value_enum, default_value_t = FaceArg::Detector)]
    face: FaceArg,
    /// The actor's subject id (ids ≥ 90000 are never used for training).
    #[arg(long, default_value_t = 90_002)]
    subject: u64,
    /// Seed of the actor's look and behaviour.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Seed of the actor's room (light, background, camera noise) apart from its behaviour's
    /// (--seed): the same person in the same room doing something else, or in another room.
    #[arg(long)]
    stage_seed: Option<u64>,
    /// Move the camera: the face this many times as large (e.g. 1.2 closer, 0.8 further).
    #[arg(long, default_value_t = 1.0)]
    camera_zoom: f32,
    /// Move the camera: where the face's centre is, as fractions of the frame (x,y).
    #[arg(long, value_delimiter = ',', value_name = "X,Y")]
    camera_at: Option<Vec<f32>>,
    /// Frames as fast as they can be processed instead of 30 FPS (latencies then mean little).
    #[arg(long)]
    fast: bool,
    /// Record the session as MCAP (frames, face, probabilities, events, commands, acks, robot
    /// state; Foxglove opens it, replay:FILE plays it back).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Store the recording's frames as JPEG (smaller; a replay is then close, not exact).
    #[arg(long, requires = "record")]
    record_jpeg: bool,
    /// Write every frame's class probabilities and events here (CSV), to tune a profile.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// No per-event log.
    #[arg(long)]
    no_log: bool,
    /// Write charts of the session here: latency.png (histograms of capture → sent, sent → ack
    /// and capture → executed, per command).
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    #[command(flatten)]
    window: WindowArgs,
    /// Every command crosses Zenoh as ROS 2 messages (`cmd_vel`, `facepilot/command`), to the
    /// simulator as a ROS 2 robot behind a router on a loopback port (feature `ros2`).
    #[arg(long)]
    ros2: bool,
}

/// Runs `facepilot demo`.
pub fn run(a: DemoArgs) -> Result<()> {
    super::ros2::check_built(a.ros2)?;
    let windowed = !a.headless && super::window::available();
    if windowed {
        super::window::leave_a_core_to_the_recognizer();
    }
    let rt = runtime()?;
    let names = vec!["r0".to_string()];
    let arena = Arena::with_course("gates").map_err(anyhow::Error::msg)?;
    let mut sc = ServerConfig::new(names.clone());
    sc.port = 0;
    let sim = rt.block_on(start(World::new(arena.clone(), &names), sc)).context("starting the simulator")?;
    let addr = format!("127.0.0.1:{}", sim.server.ports[0].tcp);
    #[cfg(feature = "ros2")]
    let (addr, _bridge) = if a.ros2 {
        let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let addr = format!("tcp/127.0.0.1:{port}");
        let opts = facepilot_ros2::SimBridgeOptions {
            zenoh: facepilot_ros2::ZenohOptions {
                mode: facepilot_ros2::Mode::Router,
                listen: vec![addr.clone()],
                ..Default::default()
            },
            keys: facepilot_ros2::KeyStyle::Rmw { domain: 0 },
            namespaces: vec!["/r0".into()],
        };
        (addr, Some(facepilot_ros2::sim_bridge::start(opts, sim.direct.clone(), sim.snapshots.clone())?))
    } else {
        (addr, None)
    };
    let window = a.window.clone();
    let handle = rt.handle().clone();
    let pilot = Pilot::new(&arena).map_err(anyhow::Error::msg)?;
    let summary = if windowed {
        super::window::alongside("facepilot demo", Some((&sim, arena)), &window, move |ready| {
            drive(a, pilot, &addr, &handle, Some(ready))
        })
    } else {
        drive(a, pilot, &addr, &handle, None)
    };
    let _ = rt.block_on(sim.shutdown());
    summary.map(|_| ())
}

/// The demo's link to the simulator at `addr`: ours, or (`ros2`) ROS 2 topics through the
/// Zenoh router there; either way the pilot gets the robot's state and the commands their acks.
fn open_link(ros2: bool, addr: &str) -> Result<Box<dyn CommandLink>> {
    #[cfg(feature = "ros2")]
    if ros2 {
        let opts = facepilot_ros2::TeleopOptions {
            zenoh: facepilot_ros2::ZenohOptions { connect: vec![addr.into()], ..Default::default() },
            keys: facepilot_ros2::KeyStyle::Rmw { domain: 0 },
            namespace: "/r0".into(),
            twist_stamped: true,
            motion: Default::default(),
        };
        return Ok(Box::new(facepilot_ros2::Ros2Link::start(opts).context("joining ROS 2 over Zenoh")?));
    }
    let _ = ros2;
    let mut cc = ClientConfig::new(addr, "demo", "r0");
    cc.subscribe = true; // the pilot watches the robot's state
    let mut client = Client::start(cc);
    wait_connected(&mut client, Duration::from_secs(5))?;
    Ok(Box::new(client))
}

/// The actor, the recognizer and the link against the simulator at `addr`, until the course is
/// done or the time is up, then the summary (printed, and to `--json`); with `gui`, the loop's
/// monitor goes to the window first; `pilot` drives the course unless `--script` is given.
fn drive(
    a: DemoArgs,
    pilot: Pilot,
    addr: &str,
    rt: &tokio::runtime::Handle,
    gui: Option<super::window::Ready>,
) -> Result<Summary> {
    let _guard = rt.enter();
    // One core for the recognizer, the other for the actor's renderer, the link and the sim.
    facepilot_model::infer::set_threads(1);
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let partner = facepilot_model::folder::load_partner(&a.model, &config)?;
    let profile = super::profile_for(a.profile.as_deref(), &a.model)?;
    let mode = match a.face {
        FaceArg::Detector => FaceMode::Detector,
        FaceArg::Truth => FaceMode::Truth,
    };
    let calibration_s = facepilot_vision::calibrate::lead_s(a.calibrate, config.window_span());
    let mut pipeline = Pipeline::new(config, &net, &profile, mode)
        .and_then(|p| p.with_partner(partner.as_ref()))
        .map_err(anyhow::Error::msg)?
        .calibrate(a.calibrate);
    let (script, pilot): (Script, Option<Box<dyn Steer>>) = match &a.script {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            (Script::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?, None)
        }
        None => (Script::default(), Some(Box::new(pilot))),
    };
    let script = script.delayed(calibration_s as f32);
    let seconds = a.duration.unwrap_or(if pilot.is_some() { 180.0 } else { script.duration_s() as f64 + 1.0 });
    let pace = if a.fast { Pace::Fast } else { Pace::RealTime };
    let mut actor = facepilot_data::actor::Actor::staged(a.subject, a.seed, a.stage_seed.unwrap_or(a.seed), &script);
    if a.camera_zoom != 1.0 || a.camera_at.is_some() {
        anyhow::ensure!((0.5..=2.0).contains(&a.camera_zoom), "--camera-zoom {} must be in [0.5, 2]", a.camera_zoom);
        let at = match a.camera_at.as_deref() {
            None => (0.5, 0.5),
            Some([x, y]) => (*x, *y),
            Some(v) => anyhow::bail!("--camera-at takes two fractions, X,Y (got {} values)", v.len()),
        };
        anyhow::ensure!(
            (0.3..=0.7).contains(&at.0) && (0.3..=0.7).contains(&at.1),
            "--camera-at {},{}: keep the face in view (each in [0.3, 0.7])",
            at.0,
            at.1
        );
        actor.move_camera(a.camera_zoom, at);
    }
    let mut source = SyntheticSource::with_actor(actor, a.subject, seconds as f32, 160, pace);
    let quiet = a.quiet;
    if !quiet {
        let over = if a.ros2 { "ROS 2 over Zenoh at " } else { "" };
        eprintln!("simulator on {over}{addr}; {}; model {}; face: {:?}", source.describe(), a.model.display(), a.face);
        if a.calibrate > 0.0 {
            eprintln!("calibrating for {} s on the actor's resting face", a.calibrate);
        }
    }
    let mut client = open_link(a.ros2, addr)?;
    let monitor = gui.map(|ready| {
        let m = Monitor::new(&source.describe(), pipeline.classes(), pipeline.thresholds());
        ready.send(m.clone());
        m
    });
    let opts = LoopOptions {
        duration_s: Some(seconds),
        print: !quiet && !a.no_log,
        record: a.record.as_deref(),
        record_format: if a.record_jpeg { ImageFormat::Jpeg } else { ImageFormat::Png },
        trace: a.trace.as_deref(),
        pilot,
        stop_button: monitor.as_ref().map(Monitor::stop_button),
        monitor: monitor.clone(),
    };
    let (log, _) = run_loop(&mut source, &mut pipeline, client.as_mut(), opts)?;
    drop(client);
    let mut summary = summarise(&log, Some(&source.actor().performances));
    if a.fast {
        // Fast frames carry the actor's 30 FPS clock, which runs ahead of the wall clock the link
        // stamps with: latencies measured from capture would be nonsense.
        summary.detection_delay_ms = None;
        summary.apex_to_executed_ms = None;
    }
    if let Some(m) = &monitor {
        let course = summary.course_time_s.map_or("course not finished".into(), |s| format!("course in {s:.1} s"));
        m.lock().finished = Some(format!(
            "demo over: {course}, {:.0} % of gestures executed; the window closes in a few seconds",
            summary.executed_ratio * 100.0
        ));
    }
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        facepilot_train::plot::latency_png(&latencies(&log, a.fast), &dir.join("latency.png"))?;
    }
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{}", summary.text());
    Ok(summary)
}

/// Each command's latencies, ms, for `--plots` (with `--fast` the capture clock is the actor's,
/// so only the round trip means anything).
fn latencies(log: &facepilot_vision::SessionLog, fast: bool) -> Vec<(&'static str, Vec<f64>)> {
    let ms = |us: u64| us as f64 / 1e3;
    let acked = || log.sent.iter().filter_map(|s| log.acks.get(&s.seq).map(|a| (s, a)));
    let mut out = Vec::new();
    if !fast {
        out.push((
            "capture → sent",
            log.sent.iter().map(|s| ms(s.sent_at_us.saturating_sub(s.captured_at_us))).collect(),
        ));
    }
    out.push(("sent → ack", acked().map(|(_, a)| ms(a.round_trip_us)).collect()));
    if !fast {
        out.push((
            "capture → executed",
            acked().map(|(s, a)| ms(a.executed_at_us.saturating_sub(s.captured_at_us))).collect(),
        ));
    }
    out
}
