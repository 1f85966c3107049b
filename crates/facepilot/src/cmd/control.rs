//! `facepilot control --connect ADDR`: drive a robot from a frame source through the recognizer
//! (`--source`), or from the keyboard (`--keyboard`); with `--ros2` (feature `ros2`), a ROS 2
//! robot over Zenoh instead.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use crossterm::event::{Event, EventStream, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::{cursor, execute, terminal};
use facepilot_protocol::{AckStatus, Client, ClientEvent, Command, CommandLink};
use facepilot_vision::recorder::ImageFormat;
use facepilot_vision::{FaceMode, Monitor, Pace, Pipeline, SourceOptions, StopButton};

use super::window::WindowArgs;
use super::{Link, runtime};

/// Arguments of `facepilot control`.
#[derive(Args, Debug)]
pub struct ControlArgs {
    /// host:port of the robot's port (not with --ros2).
    #[arg(long)]
    connect: Option<String>,
    /// Drive from the keyboard.
    #[arg(long, conflicts_with = "source")]
    keyboard: bool,
    /// Frames to recognise: synthetic[:SUBJECT], frames:DIR[@FPS] (a folder of PNG/JPEG frames, 30 FPS unless @FPS), video:FILE, replay:FILE, camera[:N].
    #[arg(long)]
    source: Option<String>,
    /// With --source synthetic: the actor's script (`<seconds> <gesture>` per line) instead of
    /// random gestures.
    #[arg(long, value_name = "FILE", requires = "source")]
    script: Option<PathBuf>,
    /// The model folder.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// A bindings profile (TOML); default: the model folder's profile.toml if it has one (an
    /// enrollment writes it), else DESIGN §2.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Seconds of calibration on the user's resting face first (keep a neutral face): gestures
    /// that face already scores get a higher threshold for the session, or are switched off
    /// (0: none, the profile's thresholds as they are).
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, value_parser = super::seconds, allow_negative_numbers = true)]
    calibrate: f64,
    /// Record the session as MCAP (frames, face, probabilities, events, commands, acks, robot
    /// state; Foxglove opens it, --source replay:FILE plays it back).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Store the recording's frames as JPEG (smaller; a replay is then close, not exact).
    #[arg(long, requires = "record")]
    record_jpeg: bool,
    /// Write every frame's class probabilities and events here (CSV), to tune a profile.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Use the synthetic frames' true face box instead of the detector.
    #[arg(long)]
    true_face: bool,
    /// Frames as fast as they can be processed (folders, replays, the synthetic actor).
    #[arg(long)]
    fast: bool,
    /// Write the session summary here as JSON.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Show the recognizer in a window: the frame and face box, class probabilities against
    /// their thresholds, the command log with acks, the link, FPS and detection delay.
    #[arg(long, requires = "source")]
    gui: bool,
    #[command(flatten)]
    window: WindowArgs,
    #[command(flatten)]
    link: Link,
    #[command(flatten)]
    ros2: super::ros2::Ros2Args,
    /// With --ros2: the robot's namespace (its cmd_vel is <NAMESPACE>/cmd_vel).
    #[cfg(feature = "ros2")]
    #[arg(long, default_value = "/", requires = "ros2")]
    namespace: String,
    /// With --ros2: publish geometry_msgs/msg/TwistStamped (what Jazzy's diff_drive_controller
    /// takes), stamped with the frame's capture time, instead of Twist.
    #[cfg(feature = "ros2")]
    #[arg(long, requires = "ros2")]
    twist_stamped: bool,
    /// With --ros2: the turn rate of LT/RT, rad/s (a turn lasts the turn step at this rate).
    #[cfg(feature = "ros2")]
    #[arg(long, default_value_t = 1.0, requires = "ros2")]
    turn_rate: f64,
}

impl ControlArgs {
    /// Where the commands go, for the user.
    fn target(&self) -> String {
        #[cfg(feature = "ros2")]
        if self.ros2.ros2 {
            return format!("ROS 2 {}", self.namespace);
        }
        self.connect.clone().unwrap_or_default()
    }

    /// `--connect`'s address (required without --ros2).
    fn address(&self) -> Result<&str> {
        self.connect.as_deref().context("say where the robot is: --connect HOST:PORT (or --ros2 for a ROS 2 robot)")
    }
}

const HELP: &str = "\
  ↑/w forward   ↓/s backward   ←/a left   →/d right   space STOP
  e ARM   x DIS   + or i speed up   p pick   o drop   c camera   q/Esc quit";

/// The key → command map (teleop_twist_keyboard-style: arrows and WASD move, space stops).
pub fn key_command(key: &KeyEvent) -> Option<Command> {
    Some(match key.code {
        KeyCode::Up | KeyCode::Char('w') => Command::Forward,
        KeyCode::Down | KeyCode::Char('s') => Command::Backward,
        KeyCode::Left | KeyCode::Char('a') => Command::TurnLeft,
        KeyCode::Right | KeyCode::Char('d') => Command::TurnRight,
        KeyCode::Char(' ') | KeyCode::Char('k') => Command::Stop,
        KeyCode::Char('e') => Command::Arm,
        KeyCode::Char('x') => Command::Disarm,
        KeyCode::Char('+') | KeyCode::Char('i') => Command::IncreaseSpeed,
        KeyCode::Char('p') => Command::Pick,
        KeyCode::Char('o') => Command::Drop,
        KeyCode::Char('c') => Command::RotateCamera,
        _ => return None,
    })
}

/// Runs `facepilot control`.
pub fn run(a: ControlArgs) -> Result<()> {
    a.ros2.check_built()?;
    anyhow::ensure!(
        !(a.ros2.ros2 && a.connect.is_some()),
        "--ros2 publishes on Zenoh: drop --connect (give --zenoh-connect ENDPOINT for a router elsewhere)"
    );
    if !a.ros2.ros2 {
        a.address()?;
    }
    if let Some(spec) = a.source.clone() {
        if a.gui && super::window::available() {
            super::window::leave_a_core_to_the_recognizer();
            let window = a.window.clone();
            return super::window::alongside("facepilot control", None, &window, move |ready| {
                run_source(&a, &spec, Some(ready))
            });
        }
        if a.gui {
            eprintln!("warning: no window (no display, or built without `view`); running headless");
        }
        return run_source(&a, &spec, None);
    }
    anyhow::ensure!(a.keyboard, "say how to control: --source SOURCE (the recognizer) or --keyboard");
    anyhow::ensure!(
        !a.ros2.ros2,
        "--keyboard speaks our own link; for a ROS 2 robot use `ros2 run teleop_twist_keyboard teleop_twist_keyboard`"
    );
    anyhow::ensure!(
        crossterm::tty::IsTty::is_tty(&std::io::stdin()),
        "--keyboard needs an interactive terminal (stdin is not a TTY); use `facepilot send` from scripts"
    );
    let addr = a.address()?.to_string();
    let config = a.link.config(&addr)?;
    runtime()?.block_on(async move {
        terminal::enable_raw_mode().context("switching the terminal to raw mode")?;
        let result = drive(Client::start(config), &addr).await;
        let _ = terminal::disable_raw_mode();
        println!();
        result
    })
}

struct Screen {
    link: String,
    last: String,
    rtt_ms: Option<f64>,
    state: String,
}

impl Screen {
    fn draw(&self, addr: &str) -> Result<()> {
        let mut out = std::io::stdout();
        execute!(out, cursor::MoveTo(0, 0), terminal::Clear(terminal::ClearType::All))?;
        let rtt = self.rtt_ms.map(|r| format!("{r:.2} ms")).unwrap_or("–".into());
        let lines = [
            format!("facepilot control → {addr}   link: {}   round trip: {rtt}", self.link),
            self.state.clone(),
            format!("last: {}", self.last),
            String::new(),
        ];
        for l in lines.iter().map(String::as_str).chain(HELP.lines()) {
            write!(out, "{l}\r\n")?;
        }
        out.flush()?;
        Ok(())
    }
}

async fn drive(mut client: Client, addr: &str) -> Result<()> {
    use futures_lite::StreamExt;
    let mut keys = EventStream::new();
    let mut screen = Screen { link: "connecting…".into(), last: "–".into(), rtt_ms: None, state: String::new() };
    let mut redraw = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            _ = redraw.tick() => screen.draw(addr)?,
            key = keys.next() => match key {
                None => return Ok(()),
                Some(Err(e)) => return Err(e.into()),
                Some(Ok(Event::Key(k))) if k.kind == KeyEventKind::Press => {
                    let quit = matches!(k.code, KeyCode::Char('q') | KeyCode::Esc)
                        || (k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL));
                    if quit {
                        client.send(Command::Stop, None, None);
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        return Ok(());
                    }
                    if let Some(c) = key_command(&k) {
                        client.send(c, None, None);
                        screen.last = format!("{c} sent");
                    }
                }
                Some(Ok(_)) => {}
            },
            ev = client.next_event() => match ev {
                None => return Ok(()),
                Some(ClientEvent::Connected(w)) => screen.link = format!("up (session {})", w.session),
                Some(ClientEvent::LinkLost(why)) => screen.link = format!("LOST: {why}"),
                Some(ClientEvent::Reconnecting { attempt, delay }) => screen.link = format!("reconnecting (attempt {attempt}, in {delay:?})"),
                Some(ClientEvent::Heartbeat(us)) => screen.rtt_ms = Some(us as f64 / 1e3),
                Some(ClientEvent::Ack { ack, command, round_trip_us, .. }) => {
                    let s = &ack.state;
                    screen.state = format!(
                        "armed: {}  stopped: {}  speed: {}  holding: {}  pose: ({:.2}, {:.2}) {:.0}°",
                        s.armed, s.stopped, s.speed_level, s.holding.as_deref().unwrap_or("–"),
                        s.pose.x, s.pose.y, s.pose.yaw.to_degrees()
                    );
                    screen.last = match ack.status {
                        AckStatus::Executed => format!("{command} executed ({:.2} ms)", round_trip_us as f64 / 1e3),
                        _ => format!("{command} {:?}: {}", ack.status, ack.reason.unwrap_or_default()),
                    };
                }
                Some(ClientEvent::Dropped { command, reason, .. }) => screen.last = format!("{command} dropped: {reason}"),
                Some(ClientEvent::ServerError(e)) => screen.last = format!("server error {}: {}", e.code, e.message),
                Some(ClientEvent::State(_)) => {}
            },
        }
    }
}

/// The link the recognizer's commands take: our own to `--connect`, or ROS 2's topics.
fn open_link(a: &ControlArgs) -> Result<Box<dyn CommandLink>> {
    #[cfg(feature = "ros2")]
    if a.ros2.ros2 {
        let namespace = facepilot_ros2::keys::namespace(&a.namespace).map_err(anyhow::Error::msg)?;
        anyhow::ensure!(
            (0.05..=3.0).contains(&a.turn_rate),
            "--turn-rate {} is not a turn rate: give rad/s, from 0.05 to 3",
            a.turn_rate
        );
        let opts = facepilot_ros2::TeleopOptions {
            zenoh: a.ros2.zenoh.options(("tcp/localhost:7447", ""), facepilot_ros2::Mode::Peer),
            keys: a.ros2.zenoh.keys(),
            namespace,
            twist_stamped: a.twist_stamped,
            motion: facepilot_ros2::Motion { turn_rate: a.turn_rate, ..Default::default() },
        };
        let link = facepilot_ros2::Ros2Link::start(opts).context("joining ROS 2 over Zenoh")?;
        eprintln!("publishing on {}", link.topics.join(", "));
        if !link.robot_seen {
            eprintln!(
                "warning: nothing subscribes to {}cmd_vel yet (is the robot up, and on the same Zenoh router?); \
                 commands go out anyway",
                if a.namespace == "/" { "/".to_string() } else { format!("{}/", a.namespace.trim_end_matches('/')) }
            );
        }
        eprintln!("(pub/sub has no acks: the summary counts commands sent, not executed)");
        return Ok(Box::new(link));
    }
    let addr = a.address()?;
    let mut cc = a.link.config(addr)?;
    cc.loop_liveness = true; // a stalled loop halts the robot, however alive the socket
    let name = cc.client.clone();
    let mut client = Client::start(cc);
    if facepilot_vision::wait_connected(&mut client, Duration::from_secs(5))?.name_in_use {
        eprintln!(
            "warning: another controller is connected to this robot as `{name}`: you share one session, \
             and each of you may see the other's motion commands refuse yours as stale (give --client a name of your own)"
        );
    }
    Ok(Box::new(client))
}

/// `--source`: the recognizer loop against the robot at `--connect` (or on ROS 2).
fn run_source(a: &ControlArgs, spec: &str, gui: Option<super::window::Ready>) -> Result<()> {
    facepilot_model::infer::set_threads(1);
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let partner = facepilot_model::folder::load_partner(&a.model, &config)?;
    let profile = super::profile_for(a.profile.as_deref(), &a.model)?;
    let script = match &a.script {
        Some(p) => {
            anyhow::ensure!(spec.starts_with("synthetic"), "--script is for --source synthetic[:SUBJECT]");
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(facepilot_data::actor::Script::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?)
        }
        None => None,
    };
    let opts = SourceOptions {
        script,
        pace: if a.fast { Pace::Fast } else { Pace::RealTime },
        seconds: a.duration.unwrap_or(60.0) as f32,
        // The synthetic actor, like a user told to, keeps a neutral face while the loop calibrates.
        rest_s: facepilot_vision::calibrate::lead_s(a.calibrate, config.window_span()) as f32,
        ..SourceOptions::default()
    };
    let mut source = facepilot_vision::source::open(spec, &opts).with_context(|| format!("opening {spec}"))?;
    let mode = if a.true_face { FaceMode::Truth } else { FaceMode::Detector };
    let mut pipeline = Pipeline::new(config, &net, &profile, mode)
        .and_then(|p| p.with_partner(partner.as_ref()))
        .map_err(anyhow::Error::msg)?
        .calibrate(a.calibrate);
    eprintln!("{} → {} (model {})", source.describe(), a.target(), a.model.display());
    if a.calibrate > 0.0 {
        eprintln!("calibrating for {} s: keep a neutral face", a.calibrate);
    }
    let rt = runtime()?;
    let _guard = rt.enter();
    let mut client = open_link(a)?;
    let monitor = gui.map(|ready| {
        let m = Monitor::new(&source.describe(), pipeline.classes(), pipeline.thresholds());
        ready.send(m.clone());
        m
    });
    // The emergency stop: the space bar, the window's STOP button, Ctrl-C.
    let button = monitor.as_ref().map_or_else(StopButton::default, Monitor::stop_button);
    let _keys = super::stop_keys::StopKeys::start(button.clone(), rt.handle());
    eprintln!("space bar: STOP; Ctrl-C: STOP and quit");
    let lo = facepilot_vision::LoopOptions {
        duration_s: a.duration,
        print: true,
        record: a.record.as_deref(),
        record_format: if a.record_jpeg { ImageFormat::Jpeg } else { ImageFormat::Png },
        trace: a.trace.as_deref(),
        pilot: None,
        monitor: monitor.clone(),
        stop_button: Some(button),
    };
    let (log, _) = facepilot_vision::run_loop(source.as_mut(), &mut pipeline, client.as_mut(), lo)?;
    drop(client); // our link stops; a ROS 2 one leaves the robot with a zero twist
    let truth = source.actor_mut().map(|actor| actor.performances.clone());
    let summary = facepilot_demo::summarise(&log, truth.as_deref());
    if let Some(p) = &a.summary {
        std::fs::write(p, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(m) = &monitor {
        m.lock().finished = Some("the source ended; the window closes in a few seconds".into());
    }
    println!("{}", summary.text());
    Ok(())
}
