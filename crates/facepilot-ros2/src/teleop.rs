//! facepilot → a ROS 2 robot: what a teleop node publishes for each of our commands.
//!
//! - `FWD`/`BWD`: `cmd_vel` at the linear speed of the current speed level (`IS` steps it);
//!   `LT`/`RT`: a timed turn (the turn step at the turn rate), then straight on again;
//!   `STOP` and face-lost: a zero twist, three times 50 ms apart (pub/sub has no ack; the
//!   robot's own `cmd_vel` timeout is the backstop);
//! - a moving twist is published again every 100 ms, so that the robot's timeout (twist_mux,
//!   diff_drive_controller: 0.5 s) halts it when we go silent; and we go silent, with a zero
//!   twist, when the control loop has not marked itself alive for [`LOOP_STALL`];
//! - `DIS` latches here: no motion twist until `ARM`;
//! - the discrete commands (`ARM`, `DIS`, `IS`, `PCK`, `DRP`, `RC`) go out as
//!   `std_msgs/msg/String` on `<ns>/facepilot/command`, each gesture event as JSON on
//!   `<ns>/facepilot/gesture`;
//! - from our own simulator, `<ns>/facepilot/applied` and `<ns>/facepilot/state`
//!   ([`crate::applied`]) come back as acks and state, as on our own link.
//!
//! [`Planner`] is the pure part (commands and clock in, messages out); [`Ros2Link`] runs it
//! on a thread of its own against Zenoh and is the control loop's [`CommandLink`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

use facepilot_protocol::{Ack, AckStatus, ClientEvent, Command, CommandLink, RobotState, now_us};
use zenoh::Wait;

use crate::applied::{Applied, hex};
use crate::keys::{KeyStyle, Qos, qualify};
use crate::msg::{Header, StringMsg, Time, Twist, TwistStamped};
use crate::session::{Node, Ros2Error, RosPublisher, ZenohOptions};

/// Linear speed per speed level, m/s (the simulator's, DESIGN §2).
pub const SPEEDS_MPS: [f64; 3] = [0.3, 0.6, 1.0];
/// How often a moving twist is published again.
pub const KEEPALIVE: Duration = Duration::from_millis(100);
/// A halt goes out this many times…
pub const HALT_REPEATS: usize = 3;
/// …this far apart.
pub const HALT_SPACING: Duration = Duration::from_millis(50);
/// The loop counts as stalled after this long without a frame (9 frames at 30 FPS; the face-lost
/// rule's 300 ms): the link then halts the robot, which has stopped by about 0.5 s, before the
/// robot's own 0.5 s `cmd_vel` timeout would even start braking.
pub const LOOP_STALL: Duration = Duration::from_millis(300);

/// How commands become motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// m/s per speed level.
    pub speeds: [f64; 3],
    /// Turn rate of `LT`/`RT`, rad/s.
    pub turn_rate: f64,
    /// Angle of one `LT`/`RT`, radians (DESIGN: 30°).
    pub turn_step: f64,
}

impl Default for Motion {
    fn default() -> Self {
        Self { speeds: SPEEDS_MPS, turn_rate: 1.0, turn_step: std::f64::consts::PI / 6.0 }
    }
}

/// One thing to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// A twist on `cmd_vel`; `halt` ones are zero and repeated.
    Twist {
        /// The velocity.
        twist: Twist,
        /// A halt (zero, sent [`HALT_REPEATS`] times).
        halt: bool,
    },
    /// A discrete command's code on `facepilot/command`.
    Discrete(&'static str),
}

/// The teleop state: speed level, drive direction, the turn in progress, the `DIS` latch.
#[derive(Debug, Clone)]
pub struct Planner {
    motion: Motion,
    level: usize,
    drive: f64,
    /// Direction (±1) and end time (µs) of the turn in progress.
    turn: Option<(f64, u64)>,
    latched: bool,
    last_sent_us: u64,
}

impl Planner {
    /// At rest, speed level 1, not latched.
    pub fn new(motion: Motion) -> Self {
        Self { motion, level: 1, drive: 0.0, turn: None, latched: false, last_sent_us: 0 }
    }

    /// The twist it wants now.
    pub fn twist(&self) -> Twist {
        let linear = self.drive * self.motion.speeds[self.level - 1];
        let angular = self.turn.map_or(0.0, |(dir, _)| dir * self.motion.turn_rate);
        Twist::planar(linear, angular)
    }

    /// Whether it is asking for motion.
    pub fn moving(&self) -> bool {
        !self.twist().is_zero()
    }

    /// Whether `DIS` is latched.
    pub fn latched(&self) -> bool {
        self.latched
    }

    fn halt(&mut self) -> Out {
        self.drive = 0.0;
        self.turn = None;
        Out::Twist { twist: Twist::default(), halt: true }
    }

    fn motion_now(&mut self, now: u64) -> Out {
        self.last_sent_us = now;
        Out::Twist { twist: self.twist(), halt: false }
    }

    /// What command `c` publishes at `now` (µs). Motion while `DIS` is latched publishes
    /// nothing (`None` in the result's first place says why).
    pub fn command(&mut self, c: Command, now: u64) -> (Option<&'static str>, Vec<Out>) {
        let motion = matches!(c, Command::Forward | Command::Backward | Command::TurnLeft | Command::TurnRight);
        if motion && self.latched {
            return (Some("DIS is latched: no motion until ARM"), vec![]);
        }
        let outs = match c {
            Command::Forward | Command::Backward => {
                self.drive = if c == Command::Forward { 1.0 } else { -1.0 };
                vec![self.motion_now(now)]
            }
            Command::TurnLeft | Command::TurnRight => {
                let dir = if c == Command::TurnLeft { 1.0 } else { -1.0 };
                let secs = self.motion.turn_step / self.motion.turn_rate;
                self.turn = Some((dir, now.saturating_add((secs * 1e6).min(60e6) as u64)));
                vec![self.motion_now(now)]
            }
            Command::Stop => vec![self.halt()],
            Command::Disarm => {
                self.latched = true;
                vec![self.halt(), Out::Discrete(c.code())]
            }
            Command::Arm => {
                self.latched = false;
                vec![Out::Discrete(c.code())]
            }
            Command::IncreaseSpeed => {
                self.level = self.level % 3 + 1;
                let mut v = vec![Out::Discrete(c.code())];
                if self.moving() {
                    v.push(self.motion_now(now));
                }
                v
            }
            Command::Pick | Command::Drop | Command::RotateCamera => vec![Out::Discrete(c.code())],
        };
        (None, outs)
    }

    /// What the clock alone publishes at `now`: the end of a turn, or the keep-alive of a
    /// moving twist.
    pub fn tick(&mut self, now: u64) -> Option<Out> {
        if let Some((_, until)) = self.turn
            && now >= until
        {
            self.turn = None;
            return Some(if self.moving() { self.motion_now(now) } else { self.halt() });
        }
        (self.moving() && now.saturating_sub(self.last_sent_us) >= KEEPALIVE.as_micros() as u64)
            .then(|| self.motion_now(now))
    }

    /// The control loop stalled: halt, and publish nothing more until a new command.
    pub fn stalled(&mut self) -> Option<Out> {
        self.moving().then(|| self.halt())
    }
}

/// Where and how to publish.
#[derive(Debug, Clone)]
pub struct TeleopOptions {
    /// Joining Zenoh.
    pub zenoh: ZenohOptions,
    /// Key layout.
    pub keys: KeyStyle,
    /// The robot's namespace (canonical: `/` or `/r0`).
    pub namespace: String,
    /// `geometry_msgs/msg/TwistStamped` instead of `Twist`.
    pub twist_stamped: bool,
    /// How commands become motion.
    pub motion: Motion,
}

enum Request {
    Send { seq: u64, command: Command, gesture: Option<(String, f32)>, captured_at_us: Option<u64> },
    Applied(Applied),
    Shutdown,
}

/// The control loop's link to a ROS 2 robot.
pub struct Ros2Link {
    tx: mpsc::Sender<Request>,
    events: mpsc::Receiver<ClientEvent>,
    alive_at_us: Arc<AtomicU64>,
    next_seq: u64,
    thread: Option<JoinHandle<()>>,
    /// Where it publishes, for the user.
    pub topics: Vec<String>,
    /// Whether the robot's `cmd_vel` had a subscriber within [`MATCH_WAIT`] of starting.
    pub robot_seen: bool,
}

/// How long [`Ros2Link::start`] waits for the robot to subscribe (a command published before
/// the route exists is lost: pub/sub keeps nothing for late joiners).
pub const MATCH_WAIT: Duration = Duration::from_secs(3);

struct Publishers {
    twist: Option<RosPublisher<Twist>>,
    stamped: Option<RosPublisher<TwistStamped>>,
    command: RosPublisher<StringMsg>,
    gesture: RosPublisher<StringMsg>,
    _sidecars: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Publishers {
    /// Publishes a twist; the publisher's GID and the sample's sequence number.
    fn twist(&mut self, t: Twist, stamp_us: u64) -> Result<([u8; 16], i64), Ros2Error> {
        match (&mut self.twist, &mut self.stamped) {
            (Some(p), _) => Ok((p.gid(), p.put(&t)?)),
            (None, Some(p)) => {
                let m = TwistStamped {
                    header: Header { stamp: Time::from_us(stamp_us), frame_id: "base_link".into() },
                    twist: t,
                };
                Ok((p.gid(), p.put(&m)?))
            }
            (None, None) => Ok(([0; 16], 0)),
        }
    }
}

impl Ros2Link {
    /// Opens the session and declares the node and its publishers (on a thread of its own,
    /// which then runs the planner).
    pub fn start(opts: TeleopOptions) -> Result<Self, Ros2Error> {
        let (tx, rx) = mpsc::channel();
        let (ready_tx, ready_rx) = mpsc::channel();
        let (events_tx, events) = mpsc::channel();
        let applied_tx = tx.clone();
        let alive_at_us = Arc::new(AtomicU64::new(now_us()));
        let alive = Arc::clone(&alive_at_us);
        let thread = std::thread::Builder::new()
            .name("ros2-teleop".into())
            .spawn(move || {
                let setup = || -> Result<(Node, Publishers), Ros2Error> {
                    let session = opts.zenoh.open()?;
                    let node = Node::new(session, opts.keys, &opts.namespace, "facepilot_control")?;
                    let ns = &opts.namespace;
                    let vel = qualify(ns, "cmd_vel");
                    let qos = Qos::reliable(10);
                    let (twist, stamped) = if opts.twist_stamped {
                        (None, Some(node.publisher(&vel, qos, true)?))
                    } else {
                        (Some(node.publisher(&vel, qos, true)?), None)
                    };
                    let command = node.publisher(&qualify(ns, "facepilot/command"), qos, true)?;
                    let gesture = node.publisher(&qualify(ns, "facepilot/gesture"), qos, false)?;
                    // Our simulator's sidecars: acks and state (a ROS 2 robot has none).
                    let sidecar = |name: &str| opts.keys.topic::<StringMsg>(&qualify(ns, name));
                    let on_applied = move |sample: zenoh::sample::Sample| {
                        let m = crate::msg::decode::<StringMsg>(&sample.payload().to_bytes());
                        if let Some(a) = m.ok().and_then(|m| serde_json::from_str::<Applied>(&m.data).ok()) {
                            let _ = applied_tx.send(Request::Applied(a));
                        }
                    };
                    let state_tx = events_tx.clone();
                    let on_state = move |sample: zenoh::sample::Sample| {
                        let m = crate::msg::decode::<StringMsg>(&sample.payload().to_bytes());
                        if let Some(s) = m.ok().and_then(|m| serde_json::from_str::<RobotState>(&m.data).ok()) {
                            let _ = state_tx.send(ClientEvent::State(s));
                        }
                    };
                    let s_applied = node.subscribe(sidecar("facepilot/applied"), on_applied)?;
                    let s_state = node.subscribe(sidecar("facepilot/state"), on_state)?;
                    Ok((node, Publishers { twist, stamped, command, gesture, _sidecars: vec![s_applied, s_state] }))
                };
                match setup() {
                    Ok((node, pubs)) => {
                        let keys: Vec<String> = [
                            pubs.twist.as_ref().map(|p| p.key().to_string()),
                            pubs.stamped.as_ref().map(|p| p.key().to_string()),
                            Some(pubs.command.key().to_string()),
                            Some(pubs.gesture.key().to_string()),
                        ]
                        .into_iter()
                        .flatten()
                        .collect();
                        let seen = match (&pubs.twist, &pubs.stamped) {
                            (Some(p), _) => p.wait_matched(MATCH_WAIT),
                            (_, Some(p)) => p.wait_matched(MATCH_WAIT),
                            _ => false,
                        };
                        let _ = ready_tx.send(Ok((keys, seen)));
                        let robot = opts.namespace.trim_start_matches('/').to_string();
                        let link = Loop { pubs, planner: Planner::new(opts.motion), events: events_tx, robot };
                        link.run(node, rx, alive);
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| Ros2Error::Config(format!("starting the ROS 2 thread: {e}")))?;
        let (topics, robot_seen) =
            ready_rx.recv().map_err(|_| Ros2Error::Config("the ROS 2 thread ended while starting".into()))??;
        Ok(Self { tx, events, alive_at_us, next_seq: now_us(), thread: Some(thread), topics, robot_seen })
    }

    /// Publishes a zero twist (three times) and stops.
    pub fn shutdown(&mut self) {
        let _ = self.tx.send(Request::Shutdown);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Ros2Link {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl CommandLink for Ros2Link {
    fn send(&mut self, command: Command, gesture: Option<(&str, f32)>, captured_at_us: Option<u64>) -> u64 {
        self.next_seq += 1;
        self.mark_alive(); // a loop that sends is running
        let gesture = gesture.map(|(g, p)| (g.to_string(), p));
        let _ = self.tx.send(Request::Send { seq: self.next_seq, command, gesture, captured_at_us });
        self.next_seq
    }

    fn mark_alive(&mut self) {
        self.alive_at_us.store(now_us(), Ordering::Relaxed);
    }

    fn try_event(&mut self) -> Option<ClientEvent> {
        self.events.try_recv().ok()
    }
}

fn report<T>(what: &str, r: Result<T, Ros2Error>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::warn!("{what}: {e}");
            eprintln!("warning: {what}: {e}");
            None
        }
    }
}

/// A command published and not yet judged by the robot: its first sample's (GID, sequence
/// number) → our seq, the command, when it went out.
type Pending = std::collections::HashMap<([u8; 16], i64), (u64, Command, u64)>;

/// The publishing thread's state.
struct Loop {
    pubs: Publishers,
    planner: Planner,
    events: mpsc::Sender<ClientEvent>,
    robot: String,
}

impl Loop {
    /// Publishes one planner output (halts repeat, on the schedule in `halts`); the sample's
    /// GID and sequence number.
    fn publish(&mut self, out: Out, stamp_us: u64, halts: &mut Vec<u64>) -> Option<([u8; 16], i64)> {
        match out {
            Out::Twist { twist, halt } => {
                let sent = report("publishing cmd_vel", self.pubs.twist(twist, stamp_us));
                if halt {
                    let now = now_us();
                    *halts = (1..HALT_REPEATS as u64).map(|k| now + k * HALT_SPACING.as_micros() as u64).collect();
                } else {
                    halts.clear(); // motion supersedes a pending halt's repeats
                }
                sent
            }
            Out::Discrete(code) => {
                let seq =
                    report("publishing facepilot/command", self.pubs.command.put(&StringMsg { data: code.into() }));
                seq.map(|s| (self.pubs.command.gid(), s))
            }
        }
    }

    /// The robot judged one of our samples: the ack of the command it started.
    fn applied(&mut self, a: Applied, pending: &mut Pending) {
        let gids = [
            self.pubs.twist.as_ref().map(|p| p.gid()),
            self.pubs.stamped.as_ref().map(|p| p.gid()),
            Some(self.pubs.command.gid()),
        ];
        let Some(gid) = gids.into_iter().flatten().find(|g| hex(g) == a.gid) else { return };
        let Some((seq, command, sent_at_us)) = pending.remove(&(gid, a.seq)) else { return };
        let executed_at_us = a.state.t_us;
        let ack = Ack {
            client: "ros2".into(),
            seq,
            status: if a.refused.is_some() { AckStatus::Rejected } else { AckStatus::Executed },
            reason: a.refused,
            received_at_us: executed_at_us,
            executed_at_us,
            state: a.state,
        };
        let round_trip_us = now_us().saturating_sub(sent_at_us);
        let _ = self.events.send(ClientEvent::Ack { ack, command, round_trip_us, sends: 1 });
    }

    fn run(mut self, node: Node, rx: mpsc::Receiver<Request>, alive: Arc<AtomicU64>) {
        let mut halts: Vec<u64> = Vec::new();
        let mut pending = Pending::new();
        let mut stalled = false;
        loop {
            let now = now_us();
            // Wake for the next halt repeat, keep-alive or the end of a turn.
            let next = halts.first().copied().unwrap_or(now + 20_000).min(now + 20_000);
            match rx.recv_timeout(Duration::from_micros(next.saturating_sub(now))) {
                Ok(Request::Send { seq, command, gesture, captured_at_us }) => {
                    stalled = false;
                    let now = now_us();
                    if let Some((g, p)) = &gesture {
                        let probability = if p.is_finite() { (*p as f64 * 1e3).round() / 1e3 } else { 0.0 };
                        let json = serde_json::json!({
                            "gesture": g,
                            "probability": probability,
                            "command": command.code(),
                            "captured_at_us": captured_at_us.unwrap_or(now),
                        });
                        let data = json.to_string();
                        report("publishing facepilot/gesture", self.pubs.gesture.put(&StringMsg { data }));
                    }
                    let (refused, outs) = self.planner.command(command, now);
                    if let Some(why) = refused {
                        let _ = self.events.send(ClientEvent::Dropped { seq, command, reason: why.into() });
                    }
                    // The ack comes from the sample that carries the command itself: the code on
                    // facepilot/command when there is one (DIS's halt twist goes first), else the twist.
                    let mut acked_by = None;
                    for out in outs {
                        let discrete = matches!(out, Out::Discrete(_));
                        let sent = self.publish(out, captured_at_us.unwrap_or(now), &mut halts);
                        if acked_by.is_none() || discrete {
                            acked_by = sent.or(acked_by);
                        }
                    }
                    if let Some(key) = acked_by {
                        pending.insert(key, (seq, command, now));
                    }
                    // Forget what was never judged (a robot without our sidecar).
                    pending.retain(|_, p| now.saturating_sub(p.2) < 10_000_000);
                }
                Ok(Request::Applied(a)) => self.applied(a, &mut pending),
                Ok(Request::Shutdown) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                    // Leave the robot halted.
                    for k in 0..HALT_REPEATS {
                        if k > 0 {
                            std::thread::sleep(HALT_SPACING);
                        }
                        report("publishing cmd_vel", self.pubs.twist(Twist::default(), now_us()));
                    }
                    drop(self.pubs);
                    let _ = node.session().close().wait();
                    return;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            let now = now_us();
            while halts.first().is_some_and(|&t| t <= now) {
                halts.remove(0);
                report("publishing cmd_vel", self.pubs.twist(Twist::default(), now));
            }
            let idle = now.saturating_sub(alive.load(Ordering::Relaxed));
            if idle > LOOP_STALL.as_micros() as u64 {
                if !stalled && let Some(out) = self.planner.stalled() {
                    eprintln!("the control loop stalled: {} halted", self.robot);
                    self.publish(out, now, &mut halts);
                }
                stalled = true;
                continue;
            }
            if let Some(out) = self.planner.tick(now) {
                self.publish(out, now, &mut halts);
            }
        }
    }
}
