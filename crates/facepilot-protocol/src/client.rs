//! The controller side of the link: `hello`, commands with increasing `seq`, heartbeats every
//! 100 ms, link loss after 3 missed heartbeats, reconnection with back-off, re-sending of
//! un-acked discrete commands (never of motion set-points; `STOP` until it is acked, first on
//! reconnect), round-trip times.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use bytes::BytesMut;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::mpsc;

use crate::command::{Command, CommandKind};
use crate::fragment::{Fragmenter, Reassembler};
use crate::frame::{Frame, encode_line, next_frame, parse_datagram};
use crate::message::{
    Ack, CommandMsg, ErrorMsg, Heartbeat, Hello, Message, PROTOCOL_VERSION, RobotState, Subscribe, Welcome,
};
use crate::time::now_us;

/// How a client connects and behaves.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// `host:port` of the robot's port.
    pub addr: String,
    /// This client's name (sessions are keyed by it: keep it stable across restarts).
    pub client: String,
    /// The robot to drive.
    pub robot: String,
    /// The server's token, if it needs one.
    pub token: Option<String>,
    /// UDP instead of TCP.
    pub udp: bool,
    /// Heartbeat period (DESIGN: 100 ms); the link is lost after 3 without an answer.
    pub heartbeat: Duration,
    /// Re-send an un-acked discrete command after this long.
    pub resend_after: Duration,
    /// Re-sends per discrete command (DESIGN: 3).
    pub max_resends: u32,
    /// A discrete command with no ack this long after its first send is given up.
    pub ack_deadline: Duration,
    /// Reconnect back-off: first delay and cap.
    pub backoff: (Duration, Duration),
    /// Ask the server to push `state` at 10 Hz.
    pub subscribe: bool,
    /// The heartbeats carry the time of the caller's last [`Client::mark_alive`] (its frame
    /// loop's liveness), so a stalled loop halts the robot although this task lives on; off,
    /// the heartbeat itself is the liveness (a client with no loop: the keyboard, `send`).
    pub loop_liveness: bool,
}

impl ClientConfig {
    /// The DESIGN defaults for a TCP client.
    pub fn new(addr: impl Into<String>, client: impl Into<String>, robot: impl Into<String>) -> Self {
        Self {
            addr: addr.into(),
            client: client.into(),
            robot: robot.into(),
            token: None,
            udp: false,
            heartbeat: Duration::from_millis(100),
            resend_after: Duration::from_millis(150),
            max_resends: 3,
            ack_deadline: Duration::from_secs(2),
            backoff: (Duration::from_millis(50), Duration::from_secs(2)),
            subscribe: false,
            loop_liveness: false,
        }
    }
}

/// What a client reports.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientEvent {
    /// Connected and welcomed.
    Connected(Welcome),
    /// The link went down (no heartbeat answer for 3 periods, a socket error, a close).
    LinkLost(String),
    /// Trying again in `delay` (attempt `attempt`).
    Reconnecting {
        /// Attempt number, from 1.
        attempt: u32,
        /// Wait before it.
        delay: Duration,
    },
    /// A command's ack, with its round trip (first send → ack).
    Ack {
        /// The ack.
        ack: Ack,
        /// What was sent.
        command: Command,
        /// Sent → acked, µs.
        round_trip_us: u64,
        /// Times it was sent (1 = no re-send).
        sends: u32,
    },
    /// A command given up on: a motion set-point not sent or not acked in time, or a discrete
    /// command that ran out of re-sends.
    Dropped {
        /// Its seq.
        seq: u64,
        /// The command.
        command: Command,
        /// Why.
        reason: String,
    },
    /// A heartbeat's round trip, µs.
    Heartbeat(u64),
    /// Pushed robot state.
    State(RobotState),
    /// An `error` from the server.
    ServerError(ErrorMsg),
}

enum Request {
    Send(CommandMsg),
    Shutdown,
}

/// A running client; commands go in with [`Client::send`], events come out of
/// [`Client::next_event`]. Dropping it stops the background task.
pub struct Client {
    tx: mpsc::UnboundedSender<Request>,
    events: mpsc::UnboundedReceiver<ClientEvent>,
    next_seq: u64,
    config: ClientConfig,
    /// When the caller's loop last ran, µs (with `loop_liveness`).
    alive_at_us: Arc<AtomicU64>,
}

/// A command waiting for its ack.
struct Pending {
    msg: CommandMsg,
    first_sent: Instant,
    last_sent: Instant,
    sends: u32,
}

impl Client {
    /// Starts the client's task (it connects, and reconnects, by itself).
    pub fn start(config: ClientConfig) -> Self {
        let (tx, rx) = mpsc::unbounded_channel();
        let (etx, events) = mpsc::unbounded_channel();
        let alive_at_us = Arc::new(AtomicU64::new(now_us()));
        let liveness = config.loop_liveness.then(|| Arc::clone(&alive_at_us));
        tokio::spawn(run(config.clone(), rx, etx, liveness));
        // Seqs start at the clock so a restarted client with the same name is not mistaken
        // for a replay of its previous life.
        Self { tx, events, next_seq: now_us(), config, alive_at_us }
    }

    /// The caller's loop is alive (call it once per frame): with `loop_liveness`, the
    /// heartbeats say so, and the robot halts 500 ms after the last call.
    pub fn mark_alive(&self) {
        self.alive_at_us.store(now_us(), Ordering::Relaxed);
    }

    /// Queues a command; returns its seq. Motion set-points are dropped (with an event)
    /// rather than queued while the link is down.
    pub fn send(&mut self, command: Command, gesture: Option<(&str, f32)>, captured_at_us: Option<u64>) -> u64 {
        self.next_seq += 1;
        let msg = CommandMsg {
            client: self.config.client.clone(),
            robot: self.config.robot.clone(),
            seq: self.next_seq,
            command,
            sent_at_us: now_us(),
            gesture: gesture.map(|g| g.0.to_string()),
            confidence: gesture.map(|g| g.1),
            captured_at_us,
        };
        let _ = self.tx.send(Request::Send(msg));
        self.next_seq
    }

    /// The next event; `None` once the client has stopped.
    pub async fn next_event(&mut self) -> Option<ClientEvent> {
        self.events.recv().await
    }

    /// An event if one is waiting.
    pub fn try_event(&mut self) -> Option<ClientEvent> {
        self.events.try_recv().ok()
    }

    /// Sends and waits for that command's ack (or its drop), up to `timeout`.
    pub async fn send_and_wait(&mut self, command: Command, timeout: Duration) -> Result<(Ack, u64), String> {
        let seq = self.send(command, None, None);
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let ev = tokio::time::timeout_at(deadline, self.next_event())
                .await
                .map_err(|_| format!("no ack for {command} within {timeout:?}"))?;
            match ev {
                None => return Err("client stopped".into()),
                Some(ClientEvent::Ack { ack, round_trip_us, .. }) if ack.seq == seq => return Ok((ack, round_trip_us)),
                Some(ClientEvent::Dropped { seq: s, reason, .. }) if s == seq => {
                    return Err(reason);
                }
                Some(ClientEvent::ServerError(e)) if e.seq == Some(seq) || e.code == "unauthorized" => {
                    return Err(format!("{}: {}", e.code, e.message));
                }
                Some(_) => {}
            }
        }
    }

    /// Stops the background task.
    pub fn shutdown(&self) {
        let _ = self.tx.send(Request::Shutdown);
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// A connected transport.
enum Link {
    Tcp { stream: TcpStream, buf: BytesMut },
    Udp { socket: UdpSocket, fragmenter: Fragmenter, reassembler: Reassembler<()>, buf: Vec<u8> },
}

impl Link {
    async fn open(c: &ClientConfig) -> std::io::Result<Self> {
        if c.udp {
            let target = tokio::net::lookup_host(&c.addr)
                .await?
                .next()
                .ok_or_else(|| std::io::Error::other(format!("cannot resolve {}", c.addr)))?;
            let local = if target.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
            let socket = UdpSocket::bind(local).await?;
            socket.connect(target).await?;
            Ok(Link::Udp {
                socket,
                fragmenter: Fragmenter::default(),
                reassembler: Reassembler::new(Duration::from_secs(1)),
                buf: vec![0; 64 * 1024],
            })
        } else {
            let stream = TcpStream::connect(&c.addr).await?;
            stream.set_nodelay(true)?;
            Ok(Link::Tcp { stream, buf: BytesMut::with_capacity(4096) })
        }
    }

    async fn send(&mut self, m: &Message) -> std::io::Result<()> {
        match self {
            Link::Tcp { stream, .. } => stream.write_all(&encode_line(m)).await,
            Link::Udp { socket, fragmenter, .. } => {
                for d in fragmenter.datagrams(m) {
                    socket.send(&d).await?;
                }
                Ok(())
            }
        }
    }

    /// The next message; protocol errors in what the server sent are reported as events.
    async fn recv(&mut self) -> std::io::Result<Result<Message, String>> {
        match self {
            Link::Tcp { stream, buf } => loop {
                if let Some(f) = next_frame(buf) {
                    return Ok(match f {
                        Frame::Message(m) => Ok(m),
                        Frame::Bad(e) | Frame::Oversize(e) => Err(e.to_string()),
                    });
                }
                if stream.read_buf(buf).await? == 0 {
                    return Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "server closed the connection"));
                }
            },
            Link::Udp { socket, reassembler, buf, .. } => loop {
                let n = socket.recv(buf).await?;
                match parse_datagram(&buf[..n]) {
                    Ok(Message::Fragment(f)) => match reassembler.push((), f, Instant::now()) {
                        Ok(Some(m)) => return Ok(Ok(m)),
                        Ok(None) => continue,
                        Err(e) => return Ok(Err(e.to_string())),
                    },
                    Ok(m) => return Ok(Ok(m)),
                    Err(e) => return Ok(Err(e.to_string())),
                }
            },
        }
    }
}

async fn run(
    c: ClientConfig,
    mut rx: mpsc::UnboundedReceiver<Request>,
    events: mpsc::UnboundedSender<ClientEvent>,
    liveness: Option<Arc<AtomicU64>>,
) {
    let emit = |e: ClientEvent| {
        let _ = events.send(e);
    };
    let mut pending: BTreeMap<u64, Pending> = BTreeMap::new();
    let mut attempt = 0u32;
    'outer: loop {
        // Connect (with back-off), say hello, wait for welcome.
        let mut link = loop {
            match connect(&c).await {
                Ok((link, welcome)) => {
                    attempt = 0;
                    emit(ClientEvent::Connected(welcome));
                    break link;
                }
                Err(reason) => {
                    let fatal = ["unauthorized", "protocol_version", "wrong_robot"];
                    if fatal.iter().any(|code| reason.starts_with(code)) {
                        // Retrying cannot help: whatever waits for the link is given up, and said so.
                        give_up_all(&mut pending, &emit, &format!("the server refused the link: {reason}"));
                        emit(ClientEvent::LinkLost(reason));
                        return;
                    }
                    attempt += 1;
                    let delay = (c.backoff.0 * 2u32.saturating_pow(attempt.min(16) - 1)).min(c.backoff.1);
                    emit(ClientEvent::Reconnecting { attempt, delay });
                    // Keep taking requests while waiting, so motion set-points are dropped now.
                    let wait = tokio::time::sleep(delay);
                    tokio::pin!(wait);
                    loop {
                        tokio::select! {
                            _ = &mut wait => break,
                            r = rx.recv() => match r {
                                None => return,
                                Some(Request::Shutdown) => return give_up_all(&mut pending, &emit, "the client shut down"),
                                Some(Request::Send(m)) => queue_offline(&mut pending, m, &emit),
                            },
                        }
                    }
                }
            }
        };
        if c.subscribe && link.send(&Message::Subscribe(Subscribe {})).await.is_err() {
            continue;
        }
        // Commands that waited for the link go (again) now, a STOP first.
        let mut waiting: Vec<&mut Pending> = pending.values_mut().collect();
        waiting.sort_by_key(|p| p.msg.command.kind() != CommandKind::Safety);
        for p in waiting {
            if link.send(&Message::Command(p.msg.clone())).await.is_err() {
                continue 'outer;
            }
            p.last_sent = Instant::now();
            p.sends += 1;
        }
        let mut hb_seq = 0u64;
        let mut hb_sent: BTreeMap<u64, Instant> = BTreeMap::new();
        let mut last_heard = Instant::now();
        let mut hb = tokio::time::interval(c.heartbeat);
        hb.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut check = tokio::time::interval(Duration::from_millis(25));
        let lost = loop {
            tokio::select! {
                r = rx.recv() => match r {
                    None => return,
                    Some(Request::Shutdown) => return give_up_all(&mut pending, &emit, "the client shut down"),
                    Some(Request::Send(m)) => {
                        let now = Instant::now();
                        if let Err(e) = link.send(&Message::Command(m.clone())).await {
                            queue_offline(&mut pending, m, &emit);
                            break format!("send failed: {e}");
                        }
                        pending.insert(m.seq, Pending { msg: m, first_sent: now, last_sent: now, sends: 1 });
                    }
                },
                _ = hb.tick() => {
                    hb_seq += 1;
                    hb_sent.insert(hb_seq, Instant::now());
                    while hb_sent.len() > 16 { hb_sent.pop_first(); }
                    // The loop's liveness; without one, this heartbeat is the task's own.
                    let alive_at_us = liveness.as_ref().map(|a| a.load(Ordering::Relaxed));
                    let m = Message::Heartbeat(Heartbeat {
                        client: c.client.clone(),
                        seq: hb_seq,
                        sent_at_us: now_us(),
                        alive_at_us,
                    });
                    if let Err(e) = link.send(&m).await {
                        break format!("send failed: {e}");
                    }
                }
                _ = check.tick() => {
                    if last_heard.elapsed() > c.heartbeat * 3 {
                        break format!("no answer for {} ms (3 heartbeats)", last_heard.elapsed().as_millis());
                    }
                    if let Err(e) = resend_due(&c, &mut link, &mut pending, &emit).await {
                        break format!("send failed: {e}");
                    }
                }
                m = link.recv() => match m {
                    Err(e) => break e.to_string(),
                    Ok(Err(bad)) => emit(ClientEvent::ServerError(ErrorMsg { code: "bad_reply".into(), message: bad, seq: None })),
                    Ok(Ok(m)) => {
                        last_heard = Instant::now();
                        match m {
                            Message::Ack(ack) => {
                                if let Some(p) = pending.remove(&ack.seq) {
                                    let round_trip_us = p.first_sent.elapsed().as_micros() as u64;
                                    emit(ClientEvent::Ack { command: p.msg.command, round_trip_us, sends: p.sends, ack });
                                }
                            }
                            Message::HeartbeatAck(a) => {
                                if let Some(t) = hb_sent.remove(&a.seq) {
                                    emit(ClientEvent::Heartbeat(t.elapsed().as_micros() as u64));
                                }
                            }
                            Message::State(s) => emit(ClientEvent::State(s)),
                            Message::Error(e) => emit(ClientEvent::ServerError(e)),
                            _ => {}
                        }
                    }
                },
            }
        };
        emit(ClientEvent::LinkLost(lost.clone()));
        // Motion set-points in flight are stale by the time the link is back.
        let stale: Vec<u64> =
            pending.iter().filter(|(_, p)| p.msg.command.kind() == CommandKind::Motion).map(|(&s, _)| s).collect();
        for s in stale {
            if let Some(p) = pending.remove(&s) {
                emit(ClientEvent::Dropped { seq: s, command: p.msg.command, reason: format!("link lost: {lost}") });
            }
        }
    }
}

/// Reports every command still waiting as given up, with `why`.
fn give_up_all(pending: &mut BTreeMap<u64, Pending>, emit: &impl Fn(ClientEvent), why: &str) {
    for (seq, p) in std::mem::take(pending) {
        emit(ClientEvent::Dropped { seq, command: p.msg.command, reason: why.to_string() });
    }
}

/// While disconnected: discrete commands and `STOP` wait for the link, motion set-points are
/// dropped.
fn queue_offline(pending: &mut BTreeMap<u64, Pending>, m: CommandMsg, emit: &impl Fn(ClientEvent)) {
    if m.command.kind() != CommandKind::Motion {
        let now = Instant::now();
        pending.insert(m.seq, Pending { msg: m, first_sent: now, last_sent: now, sends: 0 });
    } else {
        emit(ClientEvent::Dropped { seq: m.seq, command: m.command, reason: "not connected".into() });
    }
}

async fn resend_due(
    c: &ClientConfig,
    link: &mut Link,
    pending: &mut BTreeMap<u64, Pending>,
    emit: &impl Fn(ClientEvent),
) -> std::io::Result<()> {
    let mut give_up = Vec::new();
    for (&seq, p) in pending.iter_mut() {
        if p.last_sent.elapsed() < c.resend_after {
            continue;
        }
        match p.msg.command.kind() {
            CommandKind::Motion => {
                // Never replayed: a late FWD is worse than none.
                if p.first_sent.elapsed() > c.resend_after * 4 {
                    give_up.push((seq, "no ack for a motion set-point (not re-sent)".to_string()));
                }
                continue;
            }
            CommandKind::Discrete if p.sends > c.max_resends => {
                // Out of re-sends: wait for a late ack until the deadline, then give up.
                if p.first_sent.elapsed() > c.ack_deadline {
                    give_up.push((seq, format!("no ack after {} sends in {} ms", p.sends, c.ack_deadline.as_millis())));
                }
                continue;
            }
            // A STOP is never given up on.
            CommandKind::Discrete | CommandKind::Safety => {}
        }
        link.send(&Message::Command(p.msg.clone())).await?;
        p.last_sent = Instant::now();
        p.sends = p.sends.saturating_add(1);
    }
    for (seq, reason) in give_up {
        if let Some(p) = pending.remove(&seq) {
            emit(ClientEvent::Dropped { seq, command: p.msg.command, reason });
        }
    }
    Ok(())
}

async fn connect(c: &ClientConfig) -> Result<(Link, Welcome), String> {
    let mut link = Link::open(c).await.map_err(|e| format!("cannot connect to {}: {e}", c.addr))?;
    let hello = Message::Hello(Hello {
        client: c.client.clone(),
        robot: c.robot.clone(),
        protocol: PROTOCOL_VERSION,
        token: c.token.clone(),
        compress: c.udp,
    });
    link.send(&hello).await.map_err(|e| format!("sending hello: {e}"))?;
    let answer = tokio::time::timeout(Duration::from_secs(1), async {
        loop {
            match link.recv().await {
                Err(e) => return Err(format!("waiting for welcome: {e}")),
                Ok(Ok(Message::Welcome(w))) => return Ok(w),
                Ok(Ok(Message::Error(e))) => return Err(format!("{}: {}", e.code, e.message)),
                Ok(_) => {}
            }
        }
    })
    .await
    .map_err(|_| "no welcome within 1 s".to_string())??;
    if let Link::Udp { fragmenter, .. } = &mut link {
        fragmenter.compress = answer.compress;
    }
    Ok((link, answer))
}
