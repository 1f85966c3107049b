//! The bridge: a protocol server whose backend is a board on a serial line. Commands become
//! board lines; the board's `ACK`s become acks; silence on the link sends the board `STOP`.
//!
//! The serial line is read and written on threads of their own (serialport blocks), never on
//! the runtime. What comes in is bytes: a line is cut at each newline, so one noisy byte (boot
//! noise, a baud mismatch) costs only its line, which is counted and dropped; a line split by
//! a read timeout is kept whole. A board unplugged is reported, its commands refused at once,
//! and the port reopened by its path until it is back.

use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use facepilot_protocol::server::{BackendRequest, Execution, RunningServer, ServeError, ServerConfig, serve};
use facepilot_protocol::{Command, Pose, RobotState, now_us};
use tokio::sync::{mpsc, oneshot, watch};

use crate::board::{BoardLine, BoardState, command_line, parse_line};

/// A board that does not answer a command within this long is reported as not responding.
pub const BOARD_TIMEOUT: Duration = Duration::from_millis(500);
/// No command or heartbeat for this long → the bridge sends the board `STOP` (DESIGN §5).
pub const WATCHDOG: Duration = Duration::from_millis(500);
/// How often an unplugged board's port is tried again.
pub const REOPEN_EVERY: Duration = Duration::from_millis(250);
/// The longest line a board sends; a longer one is noise.
const MAX_LINE: usize = 256;

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The serial port would not open.
    #[error("cannot open serial port {port}: {source}")]
    Open {
        /// The port.
        port: String,
        /// The cause.
        source: serialport::Error,
    },
    /// The server would not start.
    #[error(transparent)]
    Serve(#[from] ServeError),
}

/// What the serial line has seen, for logs and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LineHealth {
    /// Lines dropped as noise (not UTF-8, over-long, or not a board line).
    pub dropped_lines: u64,
    /// Times the board was unplugged (the port failed).
    pub unplugged: u64,
    /// Times it was opened again after that.
    pub reopened: u64,
    /// Whether the port is open now.
    pub connected: bool,
}

/// A running bridge.
pub struct Bridge {
    /// The protocol side.
    pub server: RunningServer,
    /// Watchdog `STOP`s sent to the board so far.
    pub watchdog_stops: watch::Receiver<u64>,
    /// The serial line's health.
    pub health: watch::Receiver<LineHealth>,
}

/// The port as both serial threads share it: `None` while unplugged.
type Port = Arc<Mutex<Option<Box<dyn serialport::SerialPort>>>>;

/// A write for the writer thread, and where its outcome goes.
type WriteJob = (Vec<u8>, oneshot::Sender<Result<(), String>>);

/// Opens `port` at `baud` and serves the protocol for one robot named `robot`.
pub async fn start(port: &str, baud: u32, mut config: ServerConfig) -> Result<Bridge, BridgeError> {
    let open_err = |source| BridgeError::Open { port: port.to_string(), source };
    let serial = open(port, baud).map_err(open_err)?;
    let name = config.robots.first().cloned().unwrap_or_else(|| "r0".into());
    config.robots = vec![name.clone()];
    let shared: Port = Arc::new(Mutex::new(Some(serial.try_clone().map_err(open_err)?)));
    let (health_tx, health) = watch::channel(LineHealth { connected: true, ..LineHealth::default() });
    let (lines_tx, lines_rx) = mpsc::unbounded_channel();
    let reader =
        Reader { path: port.to_string(), baud, shared: Arc::clone(&shared), lines: lines_tx, health: health_tx };
    std::thread::Builder::new()
        .name("facepilot-serial-reader".into())
        .spawn(move || reader.run(serial))
        .map_err(|e| open_err(serialport::Error::from(e)))?;
    let (writes, writes_rx) = std::sync::mpsc::channel::<WriteJob>();
    let writer_port = Arc::clone(&shared);
    std::thread::Builder::new()
        .name("facepilot-serial-writer".into())
        .spawn(move || write_lines(&writer_port, &writes_rx))
        .map_err(|e| open_err(serialport::Error::from(e)))?;
    let (tx, rx) = mpsc::channel(256);
    let initial = RobotState { robot: name.clone(), speed_level: 1, ..Default::default() };
    let (state_tx, state_rx) = watch::channel(vec![initial]);
    let server = serve(config, tx, state_rx).await?;
    let (stops_tx, watchdog_stops) = watch::channel(0);
    let board = Board { writes, lines: lines_rx };
    tokio::spawn(run(board, rx, state_tx, stops_tx, name));
    Ok(Bridge { server, watchdog_stops, health })
}

fn open(path: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, serialport::Error> {
    serialport::new(path, baud).timeout(Duration::from_millis(50)).open()
}

/// The reading thread: bytes into lines, and the port reopened when it fails.
struct Reader {
    path: String,
    baud: u32,
    shared: Port,
    lines: mpsc::UnboundedSender<String>,
    health: watch::Sender<LineHealth>,
}

impl Reader {
    fn run(self, mut port: Box<dyn serialport::SerialPort>) {
        let mut pending: Vec<u8> = Vec::with_capacity(MAX_LINE);
        let mut skipping = false; // inside an over-long line, until its newline
        let mut buf = [0u8; 256];
        loop {
            match port.read(&mut buf) {
                // End of file: the other side hung up, as a read error says it too.
                Ok(0) => self.unplugged(&mut port, &mut pending, &mut skipping, "hung up"),
                Ok(n) => {
                    for &b in &buf[..n] {
                        match b {
                            b'\n' => {
                                let line = std::mem::take(&mut pending);
                                if std::mem::take(&mut skipping) {
                                    self.dropped();
                                } else if !self.deliver(&line) {
                                    return; // the bridge is gone
                                }
                            }
                            _ if skipping => {}
                            _ if pending.len() >= MAX_LINE => {
                                pending.clear();
                                skipping = true;
                            }
                            _ => pending.push(b),
                        }
                    }
                }
                // A read timeout keeps what it has: the rest of the line comes next.
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted) => {}
                Err(e) => self.unplugged(&mut port, &mut pending, &mut skipping, &e.to_string()),
            }
            if self.lines.is_closed() {
                return;
            }
        }
    }

    /// The port failed: say so, refuse writes, and wait for it to come back.
    fn unplugged(
        &self,
        port: &mut Box<dyn serialport::SerialPort>,
        pending: &mut Vec<u8>,
        skipping: &mut bool,
        why: &str,
    ) {
        tracing::warn!("serial port {}: {why}; the board is unplugged, reopening", self.path);
        *self.shared.lock().unwrap_or_else(|e| e.into_inner()) = None;
        self.health.send_modify(|h| {
            h.unplugged += 1;
            h.connected = false;
        });
        pending.clear();
        *skipping = false;
        if let Some(p) = self.reopen() {
            *port = p;
        }
    }

    /// One line from the board, or a count of noise; false once nobody listens.
    fn deliver(&self, line: &[u8]) -> bool {
        let text = match std::str::from_utf8(line) {
            Ok(t) => t.trim_end_matches('\r'),
            Err(_) => {
                self.dropped();
                return true;
            }
        };
        if text.trim().is_empty() {
            return true;
        }
        if parse_line(text).is_err() {
            self.dropped();
            return true;
        }
        self.lines.send(text.to_string()).is_ok()
    }

    fn dropped(&self) {
        tracing::debug!("serial port {}: a noisy line dropped", self.path);
        self.health.send_modify(|h| h.dropped_lines += 1);
    }

    /// Waits for the port to come back; `None` once nobody listens (the reader then ends).
    fn reopen(&self) -> Option<Box<dyn serialport::SerialPort>> {
        loop {
            if self.lines.is_closed() {
                return None;
            }
            std::thread::sleep(REOPEN_EVERY);
            let Ok(p) = open(&self.path, self.baud) else { continue };
            let Ok(writer) = p.try_clone() else { continue };
            *self.shared.lock().unwrap_or_else(|e| e.into_inner()) = Some(writer);
            tracing::warn!("serial port {}: the board is back", self.path);
            self.health.send_modify(|h| {
                h.reopened += 1;
                h.connected = true;
            });
            return Some(p);
        }
    }
}

/// The writing thread: each job's bytes to the port, its outcome back.
fn write_lines(port: &Port, jobs: &std::sync::mpsc::Receiver<WriteJob>) {
    while let Ok((bytes, done)) = jobs.recv() {
        let mut slot = port.lock().unwrap_or_else(|e| e.into_inner());
        let result = match slot.as_mut() {
            None => Err("the board is unplugged (reopening its port)".to_string()),
            Some(p) => p.write_all(&bytes).and_then(|_| p.flush()).map_err(|e| format!("serial write failed: {e}")),
        };
        drop(slot);
        let _ = done.send(result);
    }
}

/// The board as the bridge's task sees it: writes go to the writer thread, lines come from
/// the reader.
struct Board {
    writes: std::sync::mpsc::Sender<WriteJob>,
    lines: mpsc::UnboundedReceiver<String>,
}

impl Board {
    async fn write(&self, bytes: Vec<u8>) -> Result<(), String> {
        let (tx, rx) = oneshot::channel();
        self.writes.send((bytes, tx)).map_err(|_| "the serial writer stopped".to_string())?;
        rx.await.unwrap_or_else(|_| Err("the serial writer stopped".into()))
    }
}

fn robot_state(name: &str, b: &BoardState, last: Option<Command>) -> RobotState {
    RobotState {
        robot: name.to_string(),
        pose: Pose::default(), // the board has no odometry
        speed_level: b.speed_level,
        armed: b.armed,
        stopped: b.stopped,
        holding: b.holding.then(|| "object".to_string()),
        camera_yaw: (b.camera_deg as f32).to_radians(),
        t_us: now_us(),
        last_command: last,
        course: None,
    }
}

async fn run(
    mut board_link: Board,
    mut requests: mpsc::Receiver<BackendRequest>,
    states: watch::Sender<Vec<RobotState>>,
    stops: watch::Sender<u64>,
    name: String,
) {
    let mut seq: u32 = 0;
    let mut board = BoardState { speed_level: 1, ..Default::default() };
    let mut last_command = None;
    let mut last_alive = tokio::time::Instant::now();
    let mut moving = false;
    let mut check = tokio::time::interval(Duration::from_millis(20));
    loop {
        tokio::select! {
            req = requests.recv() => match req {
                None => return,
                Some(BackendRequest::Alive { idle, .. }) => {
                    // The client's loop last ran `idle` ago: the watchdog counts from then.
                    let at = tokio::time::Instant::now().checked_sub(idle).unwrap_or(last_alive);
                    last_alive = last_alive.max(at);
                }
                // Refused by the server already (too late): it must never run.
                Some(BackendRequest::Execute { claim, .. }) if !claim.take() => {}
                Some(BackendRequest::Execute { command, reply, .. }) => {
                    last_alive = tokio::time::Instant::now();
                    seq = seq.wrapping_add(1);
                    let result = exchange(&mut board_link, seq, command, &mut board).await;
                    if result.is_ok() {
                        last_command = Some(command);
                        moving = matches!(command, Command::Forward | Command::Backward)
                            || (moving && !matches!(command, Command::Stop | Command::Disarm));
                    }
                    let state = robot_state(&name, &board, last_command);
                    states.send_replace(vec![state.clone()]);
                    let _ = reply.send(Execution { result, executed_at_us: now_us(), state });
                }
            },
            _ = check.tick() => {
                if moving && last_alive.elapsed() >= WATCHDOG {
                    seq = seq.wrapping_add(1);
                    if exchange(&mut board_link, seq, Command::Stop, &mut board).await.is_ok() {
                        moving = false;
                        last_command = Some(Command::Stop);
                        stops.send_modify(|n| *n += 1);
                        states.send_replace(vec![robot_state(&name, &board, last_command)]);
                    }
                }
            }
        }
    }
}

/// Sends one command and waits for its `ACK` (skipping other lines).
async fn exchange(link: &mut Board, seq: u32, command: Command, board: &mut BoardState) -> Result<(), String> {
    // Lines that came in between exchanges (a late ACK, a HELLO after a reset) are old news.
    while link.lines.try_recv().is_ok() {}
    link.write(command_line(seq, command).into_bytes()).await?;
    let deadline = tokio::time::Instant::now() + BOARD_TIMEOUT;
    loop {
        let got = tokio::time::timeout_at(deadline, link.lines.recv())
            .await
            .map_err(|_| format!("the board did not answer {command} within {} ms", BOARD_TIMEOUT.as_millis()))?
            .ok_or("the serial port closed")?;
        match parse_line(&got) {
            Ok(BoardLine::Ok { seq: s, state }) if s == seq => {
                *board = state;
                return Ok(());
            }
            Ok(BoardLine::Err { seq: s, reason }) if s == seq => {
                return Err(format!("board refused {command}: {reason}"));
            }
            Ok(_) => {} // a late ACK, a PONG, a HELLO after a reset
            Err(e) => tracing::warn!("{e}"),
        }
    }
}
