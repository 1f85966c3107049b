//! The robot side of the link: one TCP (and optionally UDP) port per robot, sessions with
//! exactly-once commands, heartbeats, state push, a connection cap, tokens, graceful shutdown.
//!
//! The server only speaks the protocol; a *backend* (the simulator, the serial bridge) moves
//! the robots. It receives [`BackendRequest`]s and publishes every robot's state on a
//! `watch` channel.
//!
//! Layout: this file (config, ports, what every message but a command does, the per-peer
//! command worker), [`tcp`] (accept loop, connections), [`udp`] (the datagram loop).

mod tcp;
mod udp;

use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use crate::command::Command;
use crate::error::error_message;
use crate::message::{
    Ack, AckStatus, CommandMsg, HeartbeatAck, Message, PROTOCOL_VERSION, RobotPort, RobotState, Robots, Welcome,
};
use crate::session::{Sessions, Verdict};
use crate::time::now_us;

/// A request from the server to the backend that moves the robots.
#[derive(Debug)]
pub enum BackendRequest {
    /// Apply a command to robot `robot` (an index into the server's robot list) and reply
    /// once it has taken effect (or been refused).
    Execute {
        /// Robot index.
        robot: usize,
        /// The command.
        command: Command,
        /// Server time it arrived.
        received_at_us: u64,
        /// The client's send time, from its message (its clock, not ours).
        sent_at_us: u64,
        /// Where the outcome goes.
        reply: oneshot::Sender<Execution>,
    },
    /// A client showed it is alive (heartbeat): feeds the robot's watchdog.
    Alive {
        /// Robot index.
        robot: usize,
    },
}

/// The outcome of [`BackendRequest::Execute`].
#[derive(Debug, Clone)]
pub struct Execution {
    /// `Err(reason)` when the robot refused (disarmed, nothing to pick, …).
    pub result: Result<(), String>,
    /// When it took effect.
    pub executed_at_us: u64,
    /// The robot's state after it.
    pub state: RobotState,
}

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Robot names, one port each.
    pub robots: Vec<String>,
    /// Address to bind; loopback unless a token is set.
    pub bind: IpAddr,
    /// First port (robot i gets `port + i`), or 0 to let the OS choose each.
    pub port: u16,
    /// Also serve UDP on the same port numbers.
    pub udp: bool,
    /// Required in `hello` when set; required to bind a non-loopback address.
    pub token: Option<String>,
    /// Most simultaneous TCP connections per robot.
    pub max_connections: usize,
    /// State push period for subscribers (DESIGN: 10 Hz).
    pub state_period: Duration,
}

impl ServerConfig {
    /// Loopback, OS-chosen ports, TCP only, 64 connections per robot, 10 Hz state.
    pub fn new(robots: Vec<String>) -> Self {
        Self {
            robots,
            bind: IpAddr::from([127, 0, 0, 1]),
            port: 0,
            udp: false,
            token: None,
            max_connections: 64,
            state_period: Duration::from_millis(100),
        }
    }
}

/// Why a server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Binding a non-loopback address without a token.
    #[error("binding {0} (not loopback) needs a token: pass --token")]
    TokenRequired(IpAddr),
    /// No robots.
    #[error("no robots to serve")]
    NoRobots,
    /// A socket error.
    #[error("cannot bind {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
}

struct Shared {
    config: ServerConfig,
    ports: Vec<RobotPort>,
    sessions: Vec<Mutex<Sessions>>,
    backend: mpsc::Sender<BackendRequest>,
    states: watch::Receiver<Vec<RobotState>>,
    next_session: Mutex<u64>,
}

/// A running server; dropping it does not stop it, [`RunningServer::shutdown`] does.
pub struct RunningServer {
    /// Robot → ports.
    pub ports: Vec<RobotPort>,
    /// `true` once shutting down. A watch, not a broadcast: a connection accepted while the
    /// flag goes up still sees it (a broadcast receiver made after the send would not).
    shutdown: watch::Sender<bool>,
    tasks: Vec<JoinHandle<()>>,
}

impl RunningServer {
    /// The JSON line printed on start: `{"robots": [{"robot": …, "tcp": …, "udp": …}]}`.
    pub fn ports_json(&self) -> String {
        serde_json::json!({ "robots": self.ports }).to_string()
    }

    /// Stops accepting, closes every connection, and waits for the tasks.
    pub async fn shutdown(self) {
        let _ = self.shutdown.send(true);
        for t in self.tasks {
            let _ = t.await;
        }
    }
}

/// Binds every robot's port(s) and starts serving.
pub async fn serve(
    config: ServerConfig,
    backend: mpsc::Sender<BackendRequest>,
    states: watch::Receiver<Vec<RobotState>>,
) -> Result<RunningServer, ServeError> {
    if config.robots.is_empty() {
        return Err(ServeError::NoRobots);
    }
    if !config.bind.is_loopback() && config.token.as_deref().is_none_or(str::is_empty) {
        return Err(ServeError::TokenRequired(config.bind));
    }
    let mut listeners = Vec::new();
    let mut udps = Vec::new();
    let mut ports = Vec::new();
    for (i, robot) in config.robots.iter().enumerate() {
        let want = if config.port == 0 { 0 } else { config.port + i as u16 };
        let addr = SocketAddr::new(config.bind, want);
        let l = TcpListener::bind(addr).await.map_err(|source| ServeError::Bind { addr, source })?;
        let tcp = l.local_addr().map_err(|source| ServeError::Bind { addr, source })?.port();
        let udp = if config.udp {
            let uaddr = SocketAddr::new(config.bind, tcp);
            let u = UdpSocket::bind(uaddr).await.map_err(|source| ServeError::Bind { addr: uaddr, source })?;
            udps.push((i, u));
            Some(tcp)
        } else {
            None
        };
        listeners.push((i, l));
        ports.push(RobotPort { robot: robot.clone(), tcp, udp });
    }
    let shared = Arc::new(Shared {
        sessions: config.robots.iter().map(|_| Mutex::new(Sessions::default())).collect(),
        config,
        ports: ports.clone(),
        backend,
        states,
        next_session: Mutex::new(0),
    });
    let (shutdown, _) = watch::channel(false);
    let mut tasks = Vec::new();
    for (i, l) in listeners {
        tasks.push(tokio::spawn(tcp::accept_loop(Arc::clone(&shared), i, l, shutdown.subscribe())));
    }
    for (i, u) in udps {
        tasks.push(tokio::spawn(udp::udp_loop(Arc::clone(&shared), i, u, shutdown.subscribe())));
    }
    Ok(RunningServer { ports, shutdown, tasks })
}

/// Resolves once the shutdown flag is up (at once if it already is).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|&down| down).await;
}

/// What a connection knows about its peer.
struct Peer {
    robot: usize,
    client: Option<String>,
    subscribed: bool,
    compress: bool,
}

/// Handles one message other than a command (those go to the peer's [`CommandWorker`]);
/// returns the replies and whether to close afterwards.
fn handle(shared: &Shared, peer: &mut Peer, msg: Message) -> (Vec<Message>, bool) {
    let robot_name = &shared.config.robots[peer.robot];
    match msg {
        Message::Hello(h) => {
            if h.protocol != PROTOCOL_VERSION {
                let m = format!("protocol {} not supported (this server speaks {PROTOCOL_VERSION})", h.protocol);
                return (vec![error_message("protocol_version", m, None)], true);
            }
            if let Some(token) = &shared.config.token
                && h.token.as_deref() != Some(token.as_str())
            {
                let m = if h.token.is_some() { "wrong token" } else { "this server needs a token in hello" };
                return (vec![error_message("unauthorized", m, None)], true);
            }
            if &h.robot != robot_name {
                let m = format!("this port serves robot `{robot_name}`, not `{}` (ask `robots` for the map)", h.robot);
                return (vec![error_message("wrong_robot", m, None)], false);
            }
            peer.client = Some(h.client);
            peer.compress = h.compress;
            let session = {
                let mut n = shared.next_session.lock().unwrap_or_else(|e| e.into_inner());
                *n += 1;
                *n
            };
            let w = Welcome { robot: robot_name.clone(), session, server_time_us: now_us(), compress: h.compress };
            (vec![Message::Welcome(w)], false)
        }
        Message::Robots(_) => (vec![Message::Robots(Robots { robots: Some(shared.ports.clone()) })], false),
        Message::Heartbeat(hb) => {
            if peer.client.is_none() {
                return (vec![error_message("no_hello", "send hello before heartbeats", Some(hb.seq))], false);
            }
            let _ = shared.backend.try_send(BackendRequest::Alive { robot: peer.robot });
            (vec![Message::HeartbeatAck(HeartbeatAck { seq: hb.seq, server_time_us: now_us() })], false)
        }
        Message::Subscribe(_) => {
            peer.subscribed = true;
            (vec![], false)
        }
        Message::Command(c) => {
            // Dispatched before `handle` is called; kept total for safety.
            (vec![error_message("internal", "command reached the wrong handler", Some(c.seq))], false)
        }
        other => {
            let m = format!("a server does not accept `{}` messages", other.kind());
            (vec![error_message("bad_message", m, None)], false)
        }
    }
}

/// Runs one peer's commands in order, off the connection's read loop, so a slow robot
/// never delays heartbeat answers (which would look like a lost link).
struct CommandWorker {
    tx: mpsc::UnboundedSender<(Option<String>, CommandMsg)>,
}

impl CommandWorker {
    /// Starts the worker; each command's reply goes to `out`, tagged with `tag` (the peer's
    /// address over UDP, where one socket serves every peer).
    fn start<T: Clone + Send + 'static>(
        shared: Arc<Shared>,
        robot: usize,
        tag: T,
        out: mpsc::UnboundedSender<(T, Message)>,
    ) -> Self {
        let (tx, mut rx) = mpsc::unbounded_channel::<(Option<String>, CommandMsg)>();
        tokio::spawn(async move {
            while let Some((client, c)) = rx.recv().await {
                let peer = Peer { robot, client, subscribed: false, compress: false };
                if let Some(reply) = command(&shared, &peer, c).await
                    && out.send((tag.clone(), reply)).is_err()
                {
                    return;
                }
            }
        });
        Self { tx }
    }

    fn submit(&self, client: Option<String>, c: CommandMsg) {
        let _ = self.tx.send((client, c));
    }
}

/// Judges and applies a command; `None` for a copy of one still executing (its own ack is
/// on the way).
async fn command(shared: &Shared, peer: &Peer, c: CommandMsg) -> Option<Message> {
    let received_at_us = now_us();
    let Some(client) = peer.client.clone() else {
        return Some(error_message("no_hello", "send hello before commands", Some(c.seq)));
    };
    let robot_name = &shared.config.robots[peer.robot];
    if &c.robot != robot_name {
        let m = format!("this port serves robot `{robot_name}`, not `{}`", c.robot);
        return Some(error_message("wrong_robot", m, Some(c.seq)));
    }
    let current = || shared.states.borrow().get(peer.robot).cloned().unwrap_or_default();
    let ack = |status, reason: Option<String>, executed_at_us, state| {
        Message::Ack(Ack { client: client.clone(), seq: c.seq, status, reason, received_at_us, executed_at_us, state })
    };
    let verdict = shared.sessions[peer.robot].lock().unwrap_or_else(|e| e.into_inner()).judge(
        &client,
        c.seq,
        c.command,
        received_at_us,
    );
    Some(match verdict {
        Verdict::InFlight => return None,
        Verdict::Duplicate(done) => {
            let reason = Some(format!("seq {} was already applied", c.seq));
            ack(AckStatus::Duplicate, reason, done, current())
        }
        Verdict::Reject(reason) => ack(AckStatus::Rejected, Some(reason), received_at_us, current()),
        Verdict::Apply => {
            let (tx, rx) = oneshot::channel();
            let req = BackendRequest::Execute {
                robot: peer.robot,
                command: c.command,
                received_at_us,
                sent_at_us: c.sent_at_us,
                reply: tx,
            };
            let outcome = match shared.backend.send(req).await {
                Ok(()) => tokio::time::timeout(Duration::from_secs(2), rx).await.ok().and_then(Result::ok),
                Err(_) => None,
            };
            match outcome {
                None => {
                    let t = now_us();
                    shared.sessions[peer.robot].lock().unwrap_or_else(|e| e.into_inner()).executed(&client, c.seq, t);
                    ack(AckStatus::Rejected, Some("the robot backend is not responding".into()), t, current())
                }
                Some(ex) => {
                    shared.sessions[peer.robot].lock().unwrap_or_else(|e| e.into_inner()).executed(
                        &client,
                        c.seq,
                        ex.executed_at_us,
                    );
                    match ex.result {
                        Ok(()) => ack(AckStatus::Executed, None, ex.executed_at_us, ex.state),
                        Err(reason) => ack(AckStatus::Rejected, Some(reason), ex.executed_at_us, ex.state),
                    }
                }
            }
        }
    })
}
