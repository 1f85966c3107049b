//! The robot side of the link: one TCP (and optionally UDP) port per robot, sessions with
//! exactly-once commands, heartbeats, state push, tokens, bounds on everything a peer can make
//! the server hold, graceful shutdown.
//!
//! The server only speaks the protocol; a *backend* (the simulator, the serial bridge) moves
//! the robots. It receives [`BackendRequest`]s and publishes every robot's state on a
//! `watch` channel.
//!
//! Layout: this file (config, ports, the token, what every message but a command does, the
//! per-peer command worker), [`tcp`] (accept loop, connections), [`udp`] (the datagram loop).

mod tcp;
mod udp;

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use subtle::ConstantTimeEq;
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

/// The shortest token a server accepts: a guessable one guards nothing.
pub const MIN_TOKEN_LEN: usize = 16;

/// How long a backend has to answer a command before the server gives up on it.
pub const BACKEND_DEADLINE: Duration = Duration::from_secs(2);

/// A request from the server to the backend that moves the robots.
#[derive(Debug)]
pub enum BackendRequest {
    /// Apply a command to robot `robot` (an index into the server's robot list) and reply
    /// once it has taken effect (or been refused). The backend must [`Claim::take`] it first
    /// and skip it when that fails: the server has then acked it `rejected`.
    Execute {
        /// Robot index.
        robot: usize,
        /// The command.
        command: Command,
        /// The client that sent it, and its seq (for logs: each pair runs at most once).
        client: String,
        /// Its seq.
        seq: u64,
        /// Server time it arrived.
        received_at_us: u64,
        /// The client's send time, from its message (its clock, not ours).
        sent_at_us: u64,
        /// Who decides whether it still runs.
        claim: Claim,
        /// Where the outcome goes.
        reply: oneshot::Sender<Execution>,
    },
    /// A client showed it is alive (a heartbeat): feeds the robot's watchdog, which counts
    /// from `idle` before now (how long the client's control loop has been silent).
    Alive {
        /// Robot index.
        robot: usize,
        /// Time since the client's loop last ran (zero for a client that does not say).
        idle: Duration,
    },
}

/// The deal between the server and a backend over one command: the backend takes it before
/// executing, the server cancels it when the backend was too slow. Only one of the two wins, so
/// a command the server acked `rejected` never runs later.
#[derive(Debug, Clone, Default)]
pub struct Claim(Arc<AtomicU8>);

impl Claim {
    const OPEN: u8 = 0;
    const TAKEN: u8 = 1;
    const CANCELLED: u8 = 2;

    /// For the backend: whether it may execute the command (the server has not given up).
    pub fn take(&self) -> bool {
        self.0.compare_exchange(Self::OPEN, Self::TAKEN, Ordering::AcqRel, Ordering::Acquire).is_ok()
    }

    /// For the server: whether the command will never run (the backend had not taken it).
    fn cancel(&self) -> bool {
        self.0.compare_exchange(Self::OPEN, Self::CANCELLED, Ordering::AcqRel, Ordering::Acquire).is_ok()
    }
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
    /// When set: required (at least [`MIN_TOKEN_LEN`] characters) in `hello` before anything
    /// else is answered; required to bind a non-loopback address.
    pub token: Option<String>,
    /// Most simultaneous TCP connections per robot.
    pub max_connections: usize,
    /// Most simultaneous TCP connections per robot from one IP address, so that one host cannot
    /// take every slot.
    pub max_connections_per_address: usize,
    /// A connection that has not said `hello` this long after connecting is closed.
    pub hello_timeout: Duration,
    /// A connection (or UDP peer) that sends nothing for this long is closed (forgotten).
    pub idle_timeout: Duration,
    /// Commands a connection may have waiting for the robot; past it, `overloaded`.
    pub command_queue: usize,
    /// Most UDP peers (addresses that said `hello`) per robot.
    pub max_udp_peers: usize,
    /// State push period for subscribers (DESIGN: 10 Hz).
    pub state_period: Duration,
}

impl ServerConfig {
    /// Loopback, OS-chosen ports, TCP only, 64 connections per robot (8 per address), a hello
    /// within 2 s, 10 s of silence, 64 queued commands per connection, 256 UDP peers, 10 Hz
    /// state.
    pub fn new(robots: Vec<String>) -> Self {
        Self {
            robots,
            bind: IpAddr::from([127, 0, 0, 1]),
            port: 0,
            udp: false,
            token: None,
            max_connections: 64,
            max_connections_per_address: 8,
            hello_timeout: Duration::from_secs(2),
            idle_timeout: Duration::from_secs(10),
            command_queue: 64,
            max_udp_peers: 256,
            state_period: Duration::from_millis(100),
        }
    }
}

/// Why a server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Binding a non-loopback address without a token.
    #[error("binding {0} (not loopback) needs a token: set FACEPILOT_TOKEN (or --token-file)")]
    TokenRequired(IpAddr),
    /// A token too short to guard anything.
    #[error("the token has {0} characters: use at least {MIN_TOKEN_LEN} (a long random one)")]
    WeakToken(usize),
    /// No robots.
    #[error("no robots to serve")]
    NoRobots,
    /// Robot ports past 65535.
    #[error("robot {robot} would need port {port} + {robot}, past 65535: choose a lower --port")]
    PortRange {
        /// The first port.
        port: u16,
        /// The robot's index.
        robot: usize,
    },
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
    /// Live connections (and UDP peers) per client name, per robot.
    names: Vec<Mutex<HashMap<String, usize>>>,
    backend: mpsc::Sender<BackendRequest>,
    states: watch::Receiver<Vec<RobotState>>,
    next_session: Mutex<u64>,
}

impl Shared {
    /// Whether `given` is the server's token (compared in constant time); true when none is set.
    fn token_ok(&self, given: Option<&str>) -> bool {
        match (&self.config.token, given) {
            (None, _) => true,
            (Some(want), Some(got)) => bool::from(want.as_bytes().ct_eq(got.as_bytes())),
            (Some(_), None) => false,
        }
    }

    /// Robot `robot`'s latest state, as acks and state pushes carry it.
    fn state(&self, robot: usize) -> RobotState {
        self.states.borrow().get(robot).cloned().unwrap_or_default()
    }

    /// Counts a connection under `name`; true when another one already had it.
    fn claim_name(&self, robot: usize, name: &str) -> bool {
        let mut names = self.names[robot].lock().unwrap_or_else(|e| e.into_inner());
        let n = names.entry(name.to_string()).or_default();
        *n += 1;
        *n > 1
    }

    /// The connection that had `name` is gone.
    fn release_name(&self, robot: usize, name: &str) {
        let mut names = self.names[robot].lock().unwrap_or_else(|e| e.into_inner());
        if let Some(n) = names.get_mut(name) {
            *n -= 1;
            if *n == 0 {
                names.remove(name);
            }
        }
    }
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
    if let Some(t) = &config.token
        && t.chars().count() < MIN_TOKEN_LEN
    {
        return Err(ServeError::WeakToken(t.chars().count()));
    }
    if !config.bind.is_loopback() && config.token.is_none() {
        return Err(ServeError::TokenRequired(config.bind));
    }
    let mut listeners = Vec::new();
    let mut udps = Vec::new();
    let mut ports = Vec::new();
    for (i, robot) in config.robots.iter().enumerate() {
        let want = match config.port {
            0 => 0,
            p => u16::try_from(i)
                .ok()
                .and_then(|i| p.checked_add(i))
                .ok_or(ServeError::PortRange { port: p, robot: i })?,
        };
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
        names: config.robots.iter().map(|_| Mutex::new(HashMap::new())).collect(),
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
    /// The name its `hello` gave, once welcomed.
    client: Option<String>,
    subscribed: bool,
    compress: bool,
    /// Over UDP, where a reply to a spoofed source would go to someone else: nothing but a
    /// short error before `hello`.
    datagram: bool,
}

impl Peer {
    fn new(robot: usize, datagram: bool) -> Self {
        Self { robot, client: None, subscribed: false, compress: false, datagram }
    }
}

/// What became of a message.
struct Handled {
    /// What to send back.
    replies: Vec<Message>,
    /// Close the connection (forget the UDP peer) afterwards.
    close: bool,
    /// A `hello` with a missing or wrong token.
    unauthorized: bool,
}

impl Handled {
    fn reply(m: Message) -> Self {
        Self { replies: vec![m], close: false, unauthorized: false }
    }
}

/// Handles one message other than a command (those go to the peer's [`CommandWorker`]).
fn handle(shared: &Shared, peer: &mut Peer, msg: Message) -> Handled {
    let robot_name = &shared.config.robots[peer.robot];
    let welcomed = peer.client.is_some();
    match msg {
        Message::Hello(h) => {
            if h.protocol != PROTOCOL_VERSION {
                let m = format!("protocol {} not supported (this server speaks {PROTOCOL_VERSION})", h.protocol);
                return Handled { close: true, ..Handled::reply(error_message("protocol_version", m, None)) };
            }
            if !shared.token_ok(h.token.as_deref()) {
                let m = if h.token.is_some() { "wrong token" } else { "this server needs a token in hello" };
                return Handled {
                    close: true,
                    unauthorized: true,
                    ..Handled::reply(error_message("unauthorized", m, None))
                };
            }
            if &h.robot != robot_name {
                let m = format!("this port serves robot `{robot_name}`, not `{}` (ask `robots` for the map)", h.robot);
                return Handled::reply(error_message("wrong_robot", m, None));
            }
            if let Some(old) = peer.client.take() {
                shared.release_name(peer.robot, &old);
            }
            let name_in_use = shared.claim_name(peer.robot, &h.client);
            peer.client = Some(h.client);
            peer.compress = h.compress;
            let session = {
                let mut n = shared.next_session.lock().unwrap_or_else(|e| e.into_inner());
                *n += 1;
                *n
            };
            let w = Welcome {
                robot: robot_name.clone(),
                session,
                server_time_us: now_us(),
                compress: h.compress,
                name_in_use,
            };
            Handled::reply(Message::Welcome(w))
        }
        // The port map: for anyone on TCP without a token; with one (or over UDP, where the
        // answer would amplify a spoofed request), only after hello.
        Message::Robots(_) if welcomed || (shared.config.token.is_none() && !peer.datagram) => {
            Handled::reply(Message::Robots(Robots { robots: Some(shared.ports.clone()) }))
        }
        Message::Heartbeat(hb) if welcomed => {
            // The loop's silence, on the client's own clock (both times are its).
            let idle_us = hb.alive_at_us.map_or(0, |a| hb.sent_at_us.saturating_sub(a));
            let idle = Duration::from_micros(idle_us).min(shared.config.idle_timeout);
            let _ = shared.backend.try_send(BackendRequest::Alive { robot: peer.robot, idle });
            Handled::reply(Message::HeartbeatAck(HeartbeatAck { seq: hb.seq, server_time_us: now_us() }))
        }
        Message::Subscribe(_) if welcomed => {
            peer.subscribed = true;
            Handled { replies: vec![], close: false, unauthorized: false }
        }
        Message::Command(c) => {
            // Dispatched before `handle` is called; kept total for safety.
            Handled::reply(error_message("internal", "command reached the wrong handler", Some(c.seq)))
        }
        Message::Robots(_) | Message::Heartbeat(_) | Message::Subscribe(_) => {
            let seq = if let Message::Heartbeat(hb) = &msg { Some(hb.seq) } else { None };
            Handled::reply(error_message("no_hello", format!("send hello before `{}`", msg.kind()), seq))
        }
        other => {
            let m = format!("a server does not accept `{}` messages", other.kind());
            Handled::reply(error_message("bad_message", m, None))
        }
    }
}

/// Runs one peer's judged commands in order, off the connection's read loop, so a slow robot
/// never delays heartbeat answers (which would look like a lost link). Its queue is bounded.
struct CommandWorker {
    tx: mpsc::Sender<Judged>,
}

/// A command judged at arrival, waiting for its turn.
struct Judged {
    client: String,
    msg: CommandMsg,
    received_at_us: u64,
    /// New: the robot applies it. Otherwise a copy of one ahead of it in the queue, acked
    /// `duplicate` once that one is done.
    apply: bool,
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
        let (tx, mut rx) = mpsc::channel::<Judged>(shared.config.command_queue.max(1));
        tokio::spawn(async move {
            while let Some(j) = rx.recv().await {
                let reply = if j.apply { execute(&shared, robot, j).await } else { duplicate(&shared, robot, j) };
                if out.send((tag.clone(), reply)).is_err() {
                    return;
                }
            }
        });
        Self { tx }
    }
}

/// A command from a peer, judged at once: a copy of one already applied is answered at once
/// (a flood of replays never fills the queue), a new one and a copy of one still waiting go to
/// the peer's worker, unless its queue is full (`overloaded`). What to send back now, if
/// anything.
fn submit_command(shared: &Shared, peer: &Peer, worker: &CommandWorker, c: CommandMsg) -> Option<Message> {
    let received_at_us = now_us();
    let Some(client) = peer.client.clone() else {
        return Some(error_message("no_hello", "send hello before commands", Some(c.seq)));
    };
    let robot_name = &shared.config.robots[peer.robot];
    if &c.robot != robot_name {
        let m = format!("this port serves robot `{robot_name}`, not `{}`", c.robot);
        return Some(error_message("wrong_robot", m, Some(c.seq)));
    }
    let sessions = &shared.sessions[peer.robot];
    let verdict = sessions.lock().unwrap_or_else(|e| e.into_inner()).judge(&client, c.seq, c.command, received_at_us);
    let apply = match verdict {
        Verdict::Duplicate(done) => {
            return Some(duplicate_ack(shared, peer.robot, client, c.seq, received_at_us, done));
        }
        Verdict::Reject(reason) => {
            let state = shared.state(peer.robot);
            let status = AckStatus::Rejected;
            let (seq, reason) = (c.seq, Some(reason));
            return Some(Message::Ack(Ack {
                client,
                seq,
                status,
                reason,
                received_at_us,
                executed_at_us: received_at_us,
                state,
            }));
        }
        Verdict::InFlight => false,
        Verdict::Apply => true,
    };
    let seq = c.seq;
    let judged = Judged { client: client.clone(), msg: c, received_at_us, apply };
    worker.tx.try_send(judged).err().map(|_| {
        if apply {
            // Never queued, so never run: a re-send is judged anew.
            sessions.lock().unwrap_or_else(|e| e.into_inner()).forget(&client, seq);
        }
        error_message("overloaded", "too many commands waiting for the robot; this one is dropped", Some(seq))
    })
}

/// The ack of a copy that waited behind its original.
fn duplicate(shared: &Shared, robot: usize, j: Judged) -> Message {
    let seen = shared.sessions[robot].lock().unwrap_or_else(|e| e.into_inner()).seen(&j.client, j.msg.seq);
    let done = seen.flatten().unwrap_or(j.received_at_us);
    duplicate_ack(shared, robot, j.client, j.msg.seq, j.received_at_us, done)
}

/// The `duplicate` ack of `(client, seq)`, applied at `done_us`.
fn duplicate_ack(
    shared: &Shared,
    robot: usize,
    client: String,
    seq: u64,
    received_at_us: u64,
    done_us: u64,
) -> Message {
    Message::Ack(Ack {
        client,
        seq,
        status: AckStatus::Duplicate,
        reason: Some(format!("seq {seq} was already applied")),
        received_at_us,
        executed_at_us: done_us,
        state: shared.state(robot),
    })
}

/// Has the backend apply a judged command, within [`BACKEND_DEADLINE`]; its ack.
async fn execute(shared: &Shared, robot: usize, j: Judged) -> Message {
    let Judged { client, msg: c, received_at_us, .. } = j;
    let (tx, mut rx) = oneshot::channel();
    let claim = Claim::default();
    let req = BackendRequest::Execute {
        robot,
        command: c.command,
        client: client.clone(),
        seq: c.seq,
        received_at_us,
        sent_at_us: c.sent_at_us,
        claim: claim.clone(),
        reply: tx,
    };
    let in_time = tokio::time::timeout(BACKEND_DEADLINE, async {
        shared.backend.send(req).await.ok()?;
        (&mut rx).await.ok()
    })
    .await;
    let not_run = "the robot backend is not responding; not executed, and it never will be";
    let outcome = match in_time {
        Ok(outcome) => outcome.ok_or(not_run),
        // Too late: refused for good, unless the backend took it already, in which case it is
        // running and its outcome is on the way.
        Err(_) if claim.cancel() => Err(not_run),
        Err(_) => tokio::time::timeout(BACKEND_DEADLINE * 5, rx)
            .await
            .ok()
            .and_then(Result::ok)
            .ok_or("the robot backend took the command but never said how it went"),
    };
    let ack = |status, reason: Option<String>, executed_at_us, state| {
        Message::Ack(Ack { client: client.clone(), seq: c.seq, status, reason, received_at_us, executed_at_us, state })
    };
    let sessions = &shared.sessions[robot];
    match outcome {
        Err(why) => {
            let t = now_us();
            sessions.lock().unwrap_or_else(|e| e.into_inner()).executed(&client, c.seq, t);
            ack(AckStatus::Rejected, Some(why.into()), t, shared.state(robot))
        }
        Ok(ex) => {
            sessions.lock().unwrap_or_else(|e| e.into_inner()).executed(&client, c.seq, ex.executed_at_us);
            match ex.result {
                Ok(()) => ack(AckStatus::Executed, None, ex.executed_at_us, ex.state),
                Err(reason) => ack(AckStatus::Rejected, Some(reason), ex.executed_at_us, ex.state),
            }
        }
    }
}

/// For the fuzzer (`fuzz/fuzz_targets/session.rs`): a whole server session from raw bytes, as
/// one connection after another, with no sockets and a robot that executes every command at
/// once. The first byte picks UDP rules (bit 0) and a token (bit 1); the rest is the stream.
/// Every message goes through the same `handle`, `submit_command`, sessions and name counts as
/// on a real port; nothing may panic.
#[doc(hidden)]
pub fn fuzz_session(input: &[u8]) {
    let Some((&flags, stream)) = input.split_first() else { return };
    let mut config = ServerConfig::new(vec!["r0".into()]);
    config.command_queue = 4;
    if flags & 2 != 0 {
        config.token = Some("a-token-for-the-fuzzer".into());
    }
    let (backend, _requests) = mpsc::channel(4);
    let (_states_tx, states) = watch::channel(vec![RobotState::default()]);
    let shared = Shared {
        sessions: vec![Mutex::new(Sessions::default())],
        names: vec![Mutex::new(HashMap::new())],
        config,
        ports: Vec::new(),
        backend,
        states,
        next_session: Mutex::new(0),
    };
    let (tx, mut rx) = mpsc::channel(shared.config.command_queue);
    let worker = CommandWorker { tx };
    let mut peer = Peer::new(0, flags & 1 != 0);
    let mut buf = bytes::BytesMut::from(stream);
    while let Some(frame) = crate::frame::next_frame(&mut buf) {
        match frame {
            crate::frame::Frame::Message(Message::Command(c)) => {
                let _ = submit_command(&shared, &peer, &worker, c);
            }
            crate::frame::Frame::Message(m) => {
                if handle(&shared, &mut peer, m).close {
                    if let Some(name) = peer.client.take() {
                        shared.release_name(0, &name);
                    }
                    peer = Peer::new(0, flags & 1 != 0);
                }
            }
            crate::frame::Frame::Bad(_) | crate::frame::Frame::Oversize(_) => {}
        }
        // The robot: every waiting command runs now.
        while let Ok(j) = rx.try_recv() {
            if j.apply {
                shared.sessions[0].lock().unwrap_or_else(|e| e.into_inner()).executed(&j.client, j.msg.seq, now_us());
            } else {
                let _ = duplicate(&shared, 0, j);
            }
        }
    }
}
