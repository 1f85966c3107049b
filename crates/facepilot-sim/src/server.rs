//! The simulator behind the protocol server: one task owns the [`World`], applies commands
//! the moment they arrive (so an ack means the robot has its new set-point), and steps the
//! physics at the fixed rate, paced to the wall clock.

use std::time::{Duration, Instant};

use facepilot_protocol::server::{BackendRequest, Execution, RunningServer, ServeError, ServerConfig, serve};
use facepilot_protocol::{Command, RobotState, now_us};
use serde::Serialize;
use tokio::sync::{broadcast, mpsc, watch};
use tokio::task::JoinHandle;

use crate::world::{STEP_HZ, Snapshot, World};

/// One command the simulator judged, for logs and displays.
#[derive(Debug, Clone, Serialize)]
pub struct CommandLog {
    /// Server time, µs.
    pub t_us: u64,
    /// The robot.
    pub robot: String,
    /// The command.
    pub command: Command,
    /// The client that sent it.
    pub client: String,
    /// Its seq.
    pub seq: u64,
    /// `None` when executed, else why it was refused.
    pub refused: Option<String>,
    /// The client's send time (µs, its clock: on one machine, `t_us − sent_at_us` is the
    /// one-way link latency).
    pub sent_at_us: u64,
}

/// What reaches the simulator beside the protocol server: ROS 2's topics, whose publishers
/// get no ack from pub/sub itself.
pub enum DirectInput {
    /// A velocity command for robot `robot` (forward m/s, yaw rate rad/s).
    Twist {
        /// Robot index.
        robot: usize,
        /// Forward speed, m/s.
        linear: f32,
        /// Yaw rate, rad/s, counter-clockwise positive.
        angular: f32,
        /// Told once it took effect (or was refused), with the robot's state then.
        done: Option<Done>,
    },
    /// A discrete command for robot `robot`, from `source` (for the log).
    Command {
        /// Robot index.
        robot: usize,
        /// The command.
        command: Command,
        /// Who sent it (a topic name).
        source: String,
        /// Told once it took effect (or was refused), with the robot's state then.
        done: Option<Done>,
    },
}

/// What a [`DirectInput`] is told once judged: the outcome and the robot's state (stamped
/// with the time it took effect).
pub type Done = Box<dyn FnOnce(Result<(), String>, RobotState) + Send>;

/// A running simulator server.
pub struct SimServer {
    /// The protocol side (ports, shutdown).
    pub server: RunningServer,
    /// Commands from outside the protocol (ROS 2); they feed the watchdog too.
    pub direct: mpsc::Sender<DirectInput>,
    /// The world, updated every step.
    pub snapshots: watch::Receiver<Snapshot>,
    /// Every command judged.
    pub log: broadcast::Sender<CommandLog>,
    stop: broadcast::Sender<()>,
    task: JoinHandle<World>,
}

impl SimServer {
    /// Stops serving and returns the world as it ended.
    pub async fn shutdown(self) -> World {
        self.server.shutdown().await;
        let _ = self.stop.send(());
        match self.task.await {
            Ok(w) => w,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }
}

/// Serves `world` on `config`'s ports and runs it in real time.
pub async fn start(world: World, mut config: ServerConfig) -> Result<SimServer, ServeError> {
    config.robots = world.robot_names();
    let (tx, rx) = mpsc::channel(1024);
    let (direct, direct_rx) = mpsc::channel(1024);
    let t = now_us();
    let (state_tx, state_rx) = watch::channel(world.states(t));
    let (snap_tx, snapshots) = watch::channel(world.snapshot(t));
    let server = serve(config, tx, state_rx).await?;
    let (log, _) = broadcast::channel(256);
    let (stop, stop_rx) = broadcast::channel(1);
    let task = tokio::spawn(run(world, rx, direct_rx, state_tx, snap_tx, log.clone(), stop_rx));
    Ok(SimServer { server, direct, snapshots, log, stop, task })
}

async fn run(
    mut world: World,
    mut rx: mpsc::Receiver<BackendRequest>,
    mut direct: mpsc::Receiver<DirectInput>,
    states: watch::Sender<Vec<facepilot_protocol::RobotState>>,
    snapshots: watch::Sender<Snapshot>,
    log: broadcast::Sender<CommandLog>,
    mut stop: broadcast::Receiver<()>,
) -> World {
    let start = Instant::now();
    let sim_start = world.time_s();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / STEP_HZ));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stop.recv() => return world,
            req = rx.recv() => match req {
                None => return world,
                Some(BackendRequest::Alive { robot, idle }) => world.alive_since(robot, idle),
                // Refused by the server already (too late): it must never run.
                Some(BackendRequest::Execute { claim, .. }) if !claim.take() => {}
                Some(BackendRequest::Execute { robot, command, client, seq, sent_at_us, reply, .. }) => {
                    let result = world.execute(robot, command);
                    let t_us = now_us();
                    let state = world.state(robot, t_us);
                    let _ = log.send(CommandLog {
                        t_us,
                        robot: state.robot.clone(),
                        command,
                        client,
                        seq,
                        refused: result.as_ref().err().cloned(),
                        sent_at_us,
                    });
                    states.send_modify(|s| if let Some(slot) = s.get_mut(robot) { *slot = state.clone() });
                    let _ = reply.send(Execution { result, executed_at_us: t_us, state });
                }
            },
            Some(input) = direct.recv() => {
                let (robot, result, done) = match input {
                    DirectInput::Twist { robot, linear, angular, done } => {
                        (robot, world.drive(robot, linear, angular), done)
                    }
                    DirectInput::Command { robot, command, source, done } => {
                        let result = world.execute(robot, command);
                        let t_us = now_us();
                        let _ = log.send(CommandLog {
                            t_us,
                            robot: world.robot_names().get(robot).cloned().unwrap_or_default(),
                            command,
                            client: source,
                            seq: 0,
                            refused: result.as_ref().err().cloned(),
                            sent_at_us: t_us,
                        });
                        (robot, result, done)
                    }
                };
                if robot < world.robot_count() {
                    let state = world.state(robot, now_us());
                    states.send_modify(|s| if let Some(slot) = s.get_mut(robot) { *slot = state.clone() });
                    if let Some(done) = done {
                        done(result, state);
                    }
                }
            }
            _ = tick.tick() => {
                // Catch up with the wall clock, at most a quarter second at a time.
                let due = sim_start + start.elapsed().as_secs_f64();
                let mut n = 0;
                while world.time_s() + 0.5 / STEP_HZ < due && n < 30 {
                    world.step();
                    n += 1;
                }
                if n > 0 {
                    let t_us = now_us();
                    states.send_replace(world.states(t_us));
                    snapshots.send_replace(world.snapshot(t_us));
                }
            }
        }
    }
}
