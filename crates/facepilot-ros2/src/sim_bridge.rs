//! The simulator as a ROS 2 robot: each robot's namespace takes `cmd_vel` (`Twist` or
//! `TwistStamped`) and `facepilot/command` (`std_msgs/msg/String`: `ARM`, `DIS`, `PCK`, …),
//! and publishes `odom` (`nav_msgs/msg/Odometry`) at 30 Hz, with `/tf` (`<ns>/odom` →
//! `<ns>/base_link`), so that `teleop_twist_keyboard`, `rviz2` and Nav2 can drive and see it.
//!
//! Twists feed the robot's watchdog like our own commands (500 ms of silence while moving:
//! halt). Every publisher on a namespace is obeyed, the newest sample winning, as a ROS 2
//! robot does.

use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use facepilot_protocol::{Command, now_us};
use facepilot_sim::server::DirectInput;
use facepilot_sim::world::Snapshot;
use tokio::sync::{mpsc, watch};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;

use crate::applied::{Applied, hex, parse_attachment};
use crate::keys::{KeyStyle, Qos, qualify};
use crate::msg::{
    Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, StringMsg, TfMessage, Time, Transform,
    TransformStamped, Twist, TwistStamped, TwistWithCovariance, Vector3, decode,
};
use crate::session::{Node, Ros2Error, RosPublisher, ZenohOptions};

/// How often `odom` and `/tf` go out.
pub const ODOM_HZ: f64 = 30.0;

/// Where the simulator's robots appear.
#[derive(Debug, Clone)]
pub struct SimBridgeOptions {
    /// Joining Zenoh.
    pub zenoh: ZenohOptions,
    /// Key layout.
    pub keys: KeyStyle,
    /// One canonical namespace per robot, in the world's order (`/r0`, `/r1`, …).
    pub namespaces: Vec<String>,
}

/// The running bridge.
pub struct SimBridge {
    stop: Arc<AtomicBool>,
    malformed: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
    /// What it subscribes to and publishes, for the user.
    pub topics: Vec<String>,
}

impl SimBridge {
    /// Samples ignored so far because they did not decode (or named no command).
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }

    /// Stops publishing and leaves the Zenoh network.
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SimBridge {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// A frame name under a namespace: `/r0` + `odom` → `r0/odom` (tf frames carry no leading
/// slash).
fn frame(namespace: &str, name: &str) -> String {
    qualify(namespace, name).trim_start_matches('/').to_string()
}

/// A velocity command from a `cmd_vel` sample: `Twist` or `TwistStamped`, told apart by the
/// type in an rmw key, or by size on a bridge key (a `Twist` is 52 bytes with its header).
fn twist_of(key: &str, payload: &[u8]) -> Result<Twist, String> {
    let stamped = if key.contains("::dds_::") {
        match key.rsplit('/').nth(1) {
            Some("geometry_msgs::msg::dds_::Twist_") => false,
            Some("geometry_msgs::msg::dds_::TwistStamped_") => true,
            other => return Err(format!("{} on cmd_vel: not a Twist or TwistStamped", other.unwrap_or("?"))),
        }
    } else {
        payload.len() > 56 // a Twist is 52 bytes with its header, 56 padded
    };
    if stamped {
        decode::<TwistStamped>(payload).map(|t| t.twist).map_err(|e| e.to_string())
    } else {
        decode::<Twist>(payload).map_err(|e| e.to_string())
    }
}

/// The callback that reports a judged sample (rmw keys: one with an attachment) to the
/// publish loop, which publishes it on the robot's `facepilot/applied`.
fn done_for(
    sample: &zenoh::sample::Sample,
    robot: usize,
    tx: &std::sync::mpsc::Sender<(usize, Applied)>,
) -> Option<facepilot_sim::server::Done> {
    let (seq, gid) = parse_attachment(&sample.attachment()?.to_bytes())?;
    let tx = tx.clone();
    Some(Box::new(move |result: Result<(), String>, state| {
        let _ = tx.send((robot, Applied { gid: hex(&gid), seq, refused: result.err(), state }));
    }))
}

/// The bridge's node, its robots, the `/tf` publisher and the topics, for the user.
type Setup = (Node, Vec<Robot>, RosPublisher<TfMessage>, Vec<String>);

struct Robot {
    odom: RosPublisher<Odometry>,
    applied: RosPublisher<StringMsg>,
    state: RosPublisher<StringMsg>,
    odom_frame: String,
    base_frame: String,
    _subscribers: Vec<Subscriber<()>>,
    _tokens: Vec<LivelinessToken>,
}

/// Starts the bridge: `direct` carries what arrives to the simulator, `snapshots` what it
/// publishes.
pub fn start(
    opts: SimBridgeOptions,
    direct: mpsc::Sender<DirectInput>,
    snapshots: watch::Receiver<Snapshot>,
) -> Result<SimBridge, Ros2Error> {
    let stop = Arc::new(AtomicBool::new(false));
    let stopping = Arc::clone(&stop);
    let malformed = Arc::new(AtomicU64::new(0));
    let bad = Arc::clone(&malformed);
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (applied_tx, applied_rx) = std::sync::mpsc::channel::<(usize, Applied)>();
    let thread = std::thread::Builder::new()
        .name("ros2-sim".into())
        .spawn(move || {
            let setup = || -> Result<Setup, Ros2Error> {
                let session = opts.zenoh.open()?;
                let node = Node::new(session, opts.keys, "/", "facepilot_sim")?;
                let qos = Qos::reliable(10);
                let mut topics = Vec::new();
                let mut robots = Vec::new();
                for (i, ns) in opts.namespaces.iter().enumerate() {
                    let vel = qualify(ns, "cmd_vel");
                    let cmd = qualify(ns, "facepilot/command");
                    let warned = Arc::new(AtomicBool::new(false));
                    let (tx, snaps, warned2, label) = (direct.clone(), snapshots.clone(), warned.clone(), vel.clone());
                    let bad_twist = Arc::clone(&bad);
                    let applied = applied_tx.clone();
                    let on_twist = move |sample: zenoh::sample::Sample| {
                        let payload = sample.payload().to_bytes();
                        match twist_of(sample.key_expr().as_str(), &payload) {
                            Ok(t) => {
                                let (linear, angular) = (t.linear.x as f32, t.angular.z as f32);
                                let armed = snaps.borrow().robots.get(i).is_some_and(|r| r.armed);
                                if !armed && !t.is_zero() && !warned2.swap(true, Ordering::Relaxed) {
                                    eprintln!(
                                        "{label}: robot disarmed, twists ignored until ARM on its facepilot/command"
                                    );
                                }
                                if armed {
                                    warned2.store(false, Ordering::Relaxed);
                                }
                                let done = done_for(&sample, i, &applied);
                                let _ = tx.try_send(DirectInput::Twist { robot: i, linear, angular, done });
                            }
                            Err(e) => {
                                bad_twist.fetch_add(1, Ordering::Relaxed);
                                eprintln!("{label}: sample ignored: {e}");
                            }
                        }
                    };
                    let s_vel = node.subscribe(opts.keys.topic_any_type(&vel), on_twist)?;
                    let (tx, label) = (direct.clone(), cmd.clone());
                    let bad_command = Arc::clone(&bad);
                    let applied = applied_tx.clone();
                    let on_command = move |sample: zenoh::sample::Sample| {
                        let payload = sample.payload().to_bytes();
                        match decode::<StringMsg>(&payload) {
                            Ok(m) => match Command::from_str(m.data.trim()) {
                                Ok(command) => {
                                    let source = format!("ros2 {label}");
                                    let done = done_for(&sample, i, &applied);
                                    let _ = tx.try_send(DirectInput::Command { robot: i, command, source, done });
                                }
                                Err(e) => {
                                    bad_command.fetch_add(1, Ordering::Relaxed);
                                    eprintln!("{label}: {:?} ignored: {e}", m.data);
                                }
                            },
                            Err(e) => {
                                bad_command.fetch_add(1, Ordering::Relaxed);
                                eprintln!("{label}: sample ignored: {e}");
                            }
                        }
                    };
                    let s_cmd = node.subscribe(opts.keys.topic_any_type(&cmd), on_command)?;
                    let tokens =
                        [node.subscriber_token::<Twist>(&vel, qos)?, node.subscriber_token::<StringMsg>(&cmd, qos)?]
                            .into_iter()
                            .flatten()
                            .collect();
                    let odom_topic = qualify(ns, "odom");
                    let odom = node.publisher::<Odometry>(&odom_topic, qos, false)?;
                    let applied = node.publisher::<StringMsg>(&qualify(ns, "facepilot/applied"), qos, true)?;
                    let state = node.publisher::<StringMsg>(&qualify(ns, "facepilot/state"), qos, false)?;
                    topics.extend([format!("{vel} (in)"), format!("{cmd} (in)"), format!("{odom_topic} (out)")]);
                    robots.push(Robot {
                        odom,
                        applied,
                        state,
                        odom_frame: frame(ns, "odom"),
                        base_frame: frame(ns, "base_link"),
                        _subscribers: vec![s_vel, s_cmd],
                        _tokens: tokens,
                    });
                }
                let tf = node.publisher::<TfMessage>("/tf", Qos::reliable(100), false)?;
                topics.push("/tf (out)".into());
                Ok((node, robots, tf, topics))
            };
            match setup() {
                Ok((node, mut robots, mut tf, topics)) => {
                    let _ = ready_tx.send(Ok(topics));
                    publish_loop(&mut robots, &mut tf, &snapshots, &applied_rx, &stopping);
                    drop(robots);
                    let _ = node.session().close().wait();
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| Ros2Error::Config(format!("starting the ROS 2 thread: {e}")))?;
    let topics = ready_rx.recv().map_err(|_| Ros2Error::Config("the ROS 2 thread ended while starting".into()))??;
    Ok(SimBridge { stop, malformed, thread: Some(thread), topics })
}

/// A robot's odometry from the simulator's state.
fn odometry(snap: &Snapshot, i: usize, odom_frame: &str, base_frame: &str, stamp: Time) -> Option<Odometry> {
    let s = snap.robots.get(i)?;
    let (v, w) = snap.velocities.get(i).copied().unwrap_or_default();
    Some(Odometry {
        header: Header { stamp, frame_id: odom_frame.to_string() },
        child_frame_id: base_frame.to_string(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x: s.pose.x as f64, y: s.pose.y as f64, z: 0.0 },
                orientation: Quaternion::from_yaw(s.pose.yaw as f64),
            },
            ..Default::default()
        },
        twist: TwistWithCovariance { twist: Twist::planar(v as f64, w as f64), ..Default::default() },
    })
}

fn publish_loop(
    robots: &mut [Robot],
    tf: &mut RosPublisher<TfMessage>,
    snapshots: &watch::Receiver<Snapshot>,
    applied: &std::sync::mpsc::Receiver<(usize, Applied)>,
    stop: &AtomicBool,
) {
    let period = Duration::from_secs_f64(1.0 / ODOM_HZ);
    let mut failing = false;
    let mut next = std::time::Instant::now();
    let mut tick = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // What the robots judged goes out at once; odometry on its clock, however busy.
        let mut publish = |(i, a): (usize, Applied)| {
            if let (Some(r), Ok(json)) = (robots.get_mut(i), serde_json::to_string(&a)) {
                let _ = r.applied.put(&StringMsg { data: json });
            }
        };
        match applied.recv_timeout(next.saturating_duration_since(std::time::Instant::now())) {
            Ok(first) => {
                publish(first);
                while let Ok(more) = applied.try_recv() {
                    publish(more);
                }
                if std::time::Instant::now() < next {
                    continue;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => std::thread::sleep(period),
        }
        next += period;
        tick += 1;
        let snap = snapshots.borrow().clone();
        let stamp = Time::from_us(now_us());
        let mut transforms = Vec::with_capacity(robots.len());
        let mut result = Ok(0);
        for (i, r) in robots.iter_mut().enumerate() {
            let Some(odom) = odometry(&snap, i, &r.odom_frame, &r.base_frame, stamp) else { continue };
            let p = odom.pose.pose;
            transforms.push(TransformStamped {
                header: odom.header.clone(),
                child_frame_id: odom.child_frame_id.clone(),
                transform: Transform {
                    translation: Vector3 { x: p.position.x, y: p.position.y, z: p.position.z },
                    rotation: p.orientation,
                },
            });
            result = result.and(r.odom.put(&odom));
            // The state sidecar at 10 Hz, as our link pushes it.
            if tick.is_multiple_of(3)
                && let Ok(json) = serde_json::to_string(&snap.robots[i])
            {
                result = result.and(r.state.put(&StringMsg { data: json }));
            }
        }
        result = result.and(tf.put(&TfMessage { transforms }));
        match result {
            Err(e) if !failing => {
                eprintln!("warning: publishing odometry: {e}");
                failing = true;
            }
            Err(_) => {}
            Ok(_) => failing = false,
        }
        if next < std::time::Instant::now() {
            next = std::time::Instant::now(); // fell behind: no burst to catch up
        }
    }
}
