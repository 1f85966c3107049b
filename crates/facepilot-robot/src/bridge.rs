//! The bridge: a protocol server whose backend is a board on a serial line. Commands become
//! board lines; the board's `ACK`s become acks; silence on the link sends the board `STOP`.

use std::io::{BufRead, BufReader, Write};
use std::time::Duration;

use facepilot_protocol::server::{BackendRequest, Execution, RunningServer, ServeError, ServerConfig, serve};
use facepilot_protocol::{Command, Pose, RobotState, now_us};
use tokio::sync::{mpsc, watch};

use crate::board::{BoardLine, BoardState, command_line, parse_line};

/// A board that does not answer a command within this long is reported as not responding.
pub const BOARD_TIMEOUT: Duration = Duration::from_millis(500);
/// No command or heartbeat for this long → the bridge sends the board `STOP` (DESIGN §5).
pub const WATCHDOG: Duration = Duration::from_millis(500);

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

/// A running bridge.
pub struct Bridge {
    /// The protocol side.
    pub server: RunningServer,
    /// Watchdog `STOP`s sent to the board so far.
    pub watchdog_stops: watch::Receiver<u64>,
}

/// Opens `port` at `baud` and serves the protocol for one robot named `robot`.
pub async fn start(port: &str, baud: u32, mut config: ServerConfig) -> Result<Bridge, BridgeError> {
    let serial = serialport::new(port, baud)
        .timeout(Duration::from_millis(50))
        .open()
        .map_err(|source| BridgeError::Open { port: port.to_string(), source })?;
    let reader = serial.try_clone().map_err(|source| BridgeError::Open { port: port.to_string(), source })?;
    config.robots.truncate(1);
    let name = config.robots.first().cloned().unwrap_or_else(|| "r0".into());
    config.robots = vec![name.clone()];
    let (lines_tx, lines_rx) = mpsc::unbounded_channel();
    std::thread::Builder::new()
        .name("facepilot-serial-reader".into())
        .spawn(move || read_lines(reader, lines_tx))
        .map_err(|e| BridgeError::Open { port: port.to_string(), source: serialport::Error::from(e) })?;
    let (tx, rx) = mpsc::channel(256);
    let initial = RobotState { robot: name.clone(), speed_level: 1, ..Default::default() };
    let (state_tx, state_rx) = watch::channel(vec![initial]);
    let server = serve(config, tx, state_rx).await?;
    let (stops_tx, watchdog_stops) = watch::channel(0);
    tokio::spawn(run(serial, lines_rx, rx, state_tx, stops_tx, name));
    Ok(Bridge { server, watchdog_stops })
}

/// Reads board lines on a blocking thread (serialport is blocking) until the port closes.
fn read_lines(port: Box<dyn serialport::SerialPort>, tx: mpsc::UnboundedSender<String>) {
    let mut r = BufReader::new(port);
    let mut line = String::new();
    loop {
        line.clear();
        match r.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) => {
                if tx.send(line.trim_end().to_string()).is_err() {
                    return;
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::warn!("serial read: {e}");
                return;
            }
        }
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
    mut serial: Box<dyn serialport::SerialPort>,
    mut lines: mpsc::UnboundedReceiver<String>,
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
                    let result = exchange(&mut serial, &mut lines, seq, command, &mut board).await;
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
                    if exchange(&mut serial, &mut lines, seq, Command::Stop, &mut board).await.is_ok() {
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
async fn exchange(
    serial: &mut Box<dyn serialport::SerialPort>,
    lines: &mut mpsc::UnboundedReceiver<String>,
    seq: u32,
    command: Command,
    board: &mut BoardState,
) -> Result<(), String> {
    let line = command_line(seq, command);
    serial.write_all(line.as_bytes()).and_then(|_| serial.flush()).map_err(|e| format!("serial write failed: {e}"))?;
    let deadline = tokio::time::Instant::now() + BOARD_TIMEOUT;
    loop {
        let got = tokio::time::timeout_at(deadline, lines.recv())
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
