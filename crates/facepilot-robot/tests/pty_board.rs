//! The bridge against a pseudo-terminal playing the board: the firmware's own state machine
//! (`board_logic.c`, through [`BoardEmulator`]), behind a wire that can be noisy, slow or
//! unplugged.

use std::ffi::CStr;
use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::FromRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{AckStatus, Client, ClientConfig, Command};
use facepilot_robot::BoardEmulator;

/// Opens a pty pair: (master file, slave path).
fn pty() -> (File, String) {
    // SAFETY: plain libc calls on a descriptor we own; ptsname's buffer is copied at once.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY);
        assert!(fd >= 0, "posix_openpt failed");
        assert_eq!(libc::grantpt(fd), 0);
        assert_eq!(libc::unlockpt(fd), 0);
        let name = CStr::from_ptr(libc::ptsname(fd)).to_string_lossy().into_owned();
        // Raw from the start, as a serial line is: a new pty echoes, and the board's greeting,
        // written before the bridge opens the port and makes it raw, would come back to the board
        // as a command.
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(fd, &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(fd, libc::TCSANOW, &t), 0);
        (File::from_raw_fd(fd), name)
    }
}

/// How the wire misbehaves.
#[derive(Clone, Copy, Default)]
struct Wire {
    /// Never answer this command (a board that hangs on it).
    ignore: Option<&'static str>,
    /// Send noise (bytes that are not UTF-8, a garbage line) before every reply.
    noise: bool,
    /// Split every reply in two, with a pause longer than the bridge's read timeout between.
    split: bool,
}

/// Plays the board on the pty's master side until it closes (or `unplug` is set).
fn board(master: File, seen: Arc<Mutex<Vec<String>>>, wire: Wire, unplug: Arc<AtomicBool>) {
    let mut out = master.try_clone().unwrap();
    let mut input = master;
    let mut emu = BoardEmulator::new();
    // Boot noise, then the greeting.
    out.write_all(b"\xff\xfe\x00boot\n").unwrap();
    writeln!(out, "{}", emu.hello()).unwrap();
    let mut pending = Vec::new();
    let mut buf = [0u8; 64];
    while !unplug.load(Ordering::SeqCst) {
        if !readable(&input, 20) {
            continue;
        }
        let n = match input.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        for &b in &buf[..n] {
            if b != b'\n' {
                pending.push(b);
                continue;
            }
            let text = String::from_utf8_lossy(&std::mem::take(&mut pending)).trim().to_string();
            let cmd = text.split_whitespace().nth(1).unwrap_or("").to_string();
            seen.lock().unwrap().push(cmd.clone());
            if wire.ignore == Some(cmd.as_str()) {
                continue;
            }
            let Some(reply) = emu.handle(&text) else { continue };
            if wire.noise {
                out.write_all(b"\xc3\x28 \xff\n").unwrap();
                out.write_all(b"line noise that is no board line\n").unwrap();
            }
            if wire.split {
                let (a, b) = reply.split_at(reply.len() / 2);
                out.write_all(a.as_bytes()).unwrap();
                out.flush().unwrap();
                std::thread::sleep(Duration::from_millis(120));
                out.write_all(b.as_bytes()).unwrap();
                out.write_all(b"\n").unwrap();
            } else {
                writeln!(out, "{reply}").unwrap();
            }
        }
    }
}

/// Whether `f` has bytes to read within `ms` milliseconds.
fn readable(f: &File, ms: i32) -> bool {
    use std::os::fd::AsRawFd;
    let mut p = libc::pollfd { fd: f.as_raw_fd(), events: libc::POLLIN, revents: 0 };
    // SAFETY: one valid pollfd.
    unsafe { libc::poll(&mut p, 1, ms) > 0 }
}

/// Starts a board on `master`; setting the flag it returns unplugs it (the board's side of the
/// line closes).
fn spawn_board(master: File, seen: &Arc<Mutex<Vec<String>>>, wire: Wire) -> Arc<AtomicBool> {
    let unplug = Arc::new(AtomicBool::new(false));
    let (s, u) = (Arc::clone(seen), Arc::clone(&unplug));
    std::thread::spawn(move || board(master, s, wire, u));
    unplug
}

struct Rig {
    bridge: facepilot_robot::Bridge,
    seen: Arc<Mutex<Vec<String>>>,
    addr: String,
    unplug: Arc<AtomicBool>,
}

async fn rig(port: &Path, wire: Wire, master: File) -> Rig {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let unplug = spawn_board(master, &seen, wire);
    let bridge =
        facepilot_robot::start(port.to_str().unwrap(), 115_200, ServerConfig::new(vec!["bot".into()])).await.unwrap();
    let addr = format!("127.0.0.1:{}", bridge.server.ports[0].tcp);
    Rig { bridge, seen, addr, unplug }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_drives_the_board_and_stops_it_when_the_link_goes_quiet() {
    let (master, slave) = pty();
    let r = rig(Path::new(&slave), Wire { ignore: Some("BWD"), ..Wire::default() }, master).await;
    {
        let mut c = Client::start(ClientConfig::new(r.addr.clone(), "t", "bot"));
        let (ack, _) = c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Rejected);
        assert!(ack.reason.unwrap().contains("disarmed"));
        let (ack, _) = c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Executed);
        assert!(ack.state.armed);
        let (ack, _) = c.send_and_wait(Command::RotateCamera, Duration::from_secs(2)).await.unwrap();
        assert!((ack.state.camera_yaw - 45f32.to_radians()).abs() < 1e-5);
        // The firmware refuses DRP with nothing held, and the bridge says so.
        let (ack, _) = c.send_and_wait(Command::Drop, Duration::from_secs(2)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Rejected);
        assert!(ack.reason.unwrap().contains("not holding"));
        // A board that does not answer: the ack says so instead of hanging.
        let (ack, _) = c.send_and_wait(Command::Backward, Duration::from_secs(3)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Rejected);
        assert!(ack.reason.unwrap().contains("did not answer"), "board timeout reported");
        c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
    } // the client leaves while the robot drives
    tokio::time::sleep(Duration::from_millis(900)).await;
    assert_eq!(*r.bridge.watchdog_stops.borrow(), 1);
    let seen = r.seen.lock().unwrap().clone();
    assert_eq!(seen, ["FWD", "ARM", "RC", "DRP", "BWD", "FWD", "STOP"]);
    // The boot noise before the greeting cost one line, and nothing else.
    assert_eq!(r.bridge.health.borrow().dropped_lines, 1);
    r.bridge.server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn noise_and_replies_split_across_read_timeouts_cost_nothing_but_the_noise() {
    let (master, slave) = pty();
    let r = rig(Path::new(&slave), Wire { noise: true, split: true, ..Wire::default() }, master).await;
    let mut c = Client::start(ClientConfig::new(r.addr.clone(), "t", "bot"));
    for (cmd, want) in [(Command::Arm, AckStatus::Executed), (Command::IncreaseSpeed, AckStatus::Executed)] {
        let (ack, _) = c.send_and_wait(cmd, Duration::from_secs(3)).await.unwrap();
        assert_eq!(ack.status, want, "{cmd}: {ack:?}");
    }
    let (ack, _) = c.send_and_wait(Command::Pick, Duration::from_secs(3)).await.unwrap();
    assert!(ack.state.holding.is_some() && ack.state.speed_level == 2, "{ack:?}");
    // Boot noise, then two noisy lines before each of three replies.
    assert_eq!(r.bridge.health.borrow().dropped_lines, 1 + 3 * 2);
    r.bridge.server.shutdown().await;
}

/// A stable path to the board (a symlink, as udev gives one): replugging moves it to a new pty.
fn plug(link: &Path) -> File {
    let (master, slave) = pty();
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&slave, link).unwrap();
    master
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unplugged_board_is_reported_refused_at_once_and_reopened() {
    let dir = tempfile::tempdir().unwrap();
    let link: PathBuf = dir.path().join("ttyBOARD");
    let master = plug(&link);
    let r = rig(&link, Wire::default(), master).await;
    let mut c = Client::start(ClientConfig::new(r.addr.clone(), "t", "bot"));
    assert_eq!(c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap().0.status, AckStatus::Executed);
    // Unplug: the board's side of the line goes away, and so does its device path.
    std::fs::remove_file(&link).unwrap();
    r.unplug.store(true, Ordering::SeqCst);
    let mut health = r.bridge.health.clone();
    tokio::time::timeout(Duration::from_secs(3), health.wait_for(|h| !h.connected)).await.unwrap().unwrap();
    assert_eq!(health.borrow().unplugged, 1);
    // While unplugged: refused at once, not after the board timeout.
    let t0 = tokio::time::Instant::now();
    let (ack, _) = c.send_and_wait(Command::IncreaseSpeed, Duration::from_secs(2)).await.unwrap();
    assert_eq!(ack.status, AckStatus::Rejected);
    assert!(ack.reason.as_deref().unwrap_or("").contains("unplugged"), "{ack:?}");
    assert!(t0.elapsed() < Duration::from_millis(400), "refused after {:?}", t0.elapsed());
    // Plugged back in (a new pty behind the same path): reopened, and it drives again.
    let master = plug(&link);
    let _unplug_again = spawn_board(master, &r.seen, Wire::default());
    tokio::time::timeout(Duration::from_secs(3), health.wait_for(|h| h.connected)).await.unwrap().unwrap();
    assert_eq!(health.borrow().reopened, 1);
    // A fresh board: disarmed again.
    assert_eq!(c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap().0.status, AckStatus::Executed);
    assert_eq!(c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap().0.status, AckStatus::Executed);
    r.bridge.server.shutdown().await;
}

#[tokio::test]
async fn a_missing_serial_port_is_a_clear_error() {
    let e = facepilot_robot::start("/dev/does-not-exist", 9600, ServerConfig::new(vec!["bot".into()]))
        .await
        .err()
        .expect("no such port");
    assert!(e.to_string().contains("/dev/does-not-exist"), "{e}");
}
