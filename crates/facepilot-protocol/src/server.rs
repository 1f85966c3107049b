//! The robot side of the link: one TCP (and optionally UDP) port per robot, sessions with
//! exactly-once commands, heartbeats, state push, a connection cap, tokens, graceful shutdown.
//!
//! The server only speaks the protocol; a *backend* (the simulator, the serial bridge) moves
//! the robots. It receives [`BackendRequest`]s and publishes every robot's state on a
//! `watch` channel.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bytes::BytesMut;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::{Semaphore, mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use crate::command::Command;
use crate::error::error_message;
use crate::fragment::{Fragmenter, Reassembler};
use crate::frame::{Frame, MAX_DATAGRAM, encode_line, next_frame, parse_datagram};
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
        tasks.push(tokio::spawn(accept_loop(Arc::clone(&shared), i, l, shutdown.subscribe())));
    }
    for (i, u) in udps {
        tasks.push(tokio::spawn(udp_loop(Arc::clone(&shared), i, u, shutdown.subscribe())));
    }
    Ok(RunningServer { ports, shutdown, tasks })
}

/// Resolves once the shutdown flag is up (at once if it already is).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|&down| down).await;
}

async fn accept_loop(shared: Arc<Shared>, robot: usize, listener: TcpListener, mut stop: watch::Receiver<bool>) {
    let permits = Arc::new(Semaphore::new(shared.config.max_connections));
    let mut conns = Vec::new();
    let mut backoff = Duration::from_millis(10);
    loop {
        let accepted = tokio::select! {
            _ = stopped(&mut stop) => break,
            a = listener.accept() => a,
        };
        let (mut stream, peer) = match accepted {
            Ok(a) => {
                backoff = Duration::from_millis(10);
                a
            }
            Err(e) => {
                // Out of descriptors and the like: wait and retry rather than spin or die.
                tracing::warn!("accept on robot {robot}: {e}; retrying in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(1));
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let Ok(permit) = Arc::clone(&permits).try_acquire_owned() else {
            let msg = error_message("too_many_connections", "connection limit reached; try later", None);
            let _ = stream.write_all(&encode_line(&msg)).await;
            continue;
        };
        let s = Arc::clone(&shared);
        let stop_conn = stop.clone();
        conns.retain(|h: &JoinHandle<()>| !h.is_finished());
        conns.push(tokio::spawn(async move {
            if let Err(e) = tcp_connection(s, robot, stream, stop_conn).await {
                tracing::debug!("connection from {peer}: {e}");
            }
            drop(permit);
        }));
    }
    for c in conns {
        let _ = c.await;
    }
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

async fn tcp_connection(
    shared: Arc<Shared>,
    robot: usize,
    stream: TcpStream,
    mut stop: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let (mut rd, mut wr) = stream.into_split();
    let mut buf = BytesMut::with_capacity(4096);
    let mut peer = Peer { robot, client: None, subscribed: false, compress: false };
    let (acks_tx, mut acks) = mpsc::unbounded_channel();
    let worker = CommandWorker::start(Arc::clone(&shared), robot, (), acks_tx);
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stopped(&mut stop) => return Ok(()),
            _ = tick.tick(), if peer.subscribed => {
                let state = shared.states.borrow().get(robot).cloned().unwrap_or_default();
                wr.write_all(&encode_line(&Message::State(state))).await?;
            }
            Some(((), ack)) = acks.recv() => wr.write_all(&encode_line(&ack)).await?,
            n = rd.read_buf(&mut buf) => {
                if n? == 0 {
                    return Ok(()); // peer closed; a truncated last line is simply dropped
                }
                let mut out = Vec::new();
                let mut close = false;
                while let Some(frame) = next_frame(&mut buf) {
                    match frame {
                        Frame::Message(Message::Command(c)) => worker.submit(peer.client.clone(), c),
                        Frame::Message(m) => {
                            let (replies, c) = handle(&shared, &mut peer, m);
                            out.extend(replies.iter().flat_map(encode_line));
                            if c {
                                close = true;
                                break;
                            }
                        }
                        Frame::Bad(e) => out.extend(encode_line(&e.to_message())),
                        Frame::Oversize(e) => {
                            out.extend(encode_line(&e.to_message()));
                            close = true;
                            break;
                        }
                    }
                }
                if !out.is_empty() {
                    wr.write_all(&out).await?;
                }
                if close {
                    let _ = wr.shutdown().await;
                    return Ok(());
                }
            }
        }
    }
}

/// A UDP peer, by source address.
struct UdpPeer {
    peer: Peer,
    fragmenter: Fragmenter,
    last_seen: Instant,
    worker: CommandWorker,
}

async fn udp_loop(shared: Arc<Shared>, robot: usize, socket: UdpSocket, mut stop: watch::Receiver<bool>) {
    let mut peers: HashMap<SocketAddr, UdpPeer> = HashMap::new();
    let mut reassembler = Reassembler::new(Duration::from_secs(1));
    let mut buf = vec![0u8; 64 * 1024];
    // Command replies from every peer's worker, with the address they go to.
    let (acks_tx, mut acks) = mpsc::unbounded_channel::<(SocketAddr, Message)>();
    let mut tick = tokio::time::interval(shared.config.state_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stopped(&mut stop) => return,
            _ = tick.tick() => {
                // Forget peers silent for a minute; push state to subscribers.
                peers.retain(|_, p| p.last_seen.elapsed() < Duration::from_secs(60));
                let state = shared.states.borrow().get(robot).cloned().unwrap_or_default();
                for (addr, p) in peers.iter_mut().filter(|(_, p)| p.peer.subscribed) {
                    for d in p.fragmenter.datagrams(&Message::State(state.clone())) {
                        let _ = socket.send_to(&d, *addr).await;
                    }
                }
            }
            Some((to, ack)) = acks.recv() => {
                if let Some(p) = peers.get_mut(&to) {
                    for d in p.fragmenter.datagrams(&ack) {
                        let _ = socket.send_to(&d, to).await;
                    }
                }
            }
            r = socket.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                let entry = peers.entry(from).or_insert_with(|| UdpPeer {
                    peer: Peer { robot, client: None, subscribed: false, compress: false },
                    fragmenter: Fragmenter::default(),
                    last_seen: Instant::now(),
                    worker: CommandWorker::start(Arc::clone(&shared), robot, from, acks_tx.clone()),
                });
                entry.last_seen = Instant::now();
                let msg = match parse_datagram(&buf[..n]) {
                    Ok(Message::Fragment(f)) => match reassembler.push(from, f, Instant::now()) {
                        Ok(Some(m)) => Ok(m),
                        Ok(None) => continue,
                        Err(e) => Err(e),
                    },
                    other => other,
                };
                let replies = match msg {
                    Ok(Message::Command(c)) => {
                        entry.worker.submit(entry.peer.client.clone(), c);
                        vec![]
                    }
                    Ok(m) => {
                        let (replies, close) = handle(&shared, &mut entry.peer, m);
                        entry.fragmenter.compress = entry.peer.compress;
                        if close {
                            entry.peer.client = None;
                        }
                        replies
                    }
                    Err(e) => vec![e.to_message()],
                };
                for r in replies {
                    for d in entry.fragmenter.datagrams(&r) {
                        debug_assert!(d.len() <= MAX_DATAGRAM);
                        let _ = socket.send_to(&d, from).await;
                    }
                }
            }
        }
    }
}
