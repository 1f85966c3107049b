//! The bridge against a pseudo-terminal playing the board (a small emulator of the sketch).

use std::ffi::CStr;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::FromRawFd;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use facepilot_protocol::server::ServerConfig;
use facepilot_protocol::{AckStatus, Client, ClientConfig, Command};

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

/// Plays the firmware: the same state machine and replies as `facepilot_board.ino`.
fn board(master: File, seen: Arc<Mutex<Vec<String>>>, ignore: &'static str) {
    let mut out = master.try_clone().unwrap();
    let mut r = BufReader::new(master);
    let (mut armed, mut stopped, mut speed, mut holding, mut cam) = (false, false, 1, false, 0);
    writeln!(out, "HELLO facepilot-board 1").unwrap();
    let mut line = String::new();
    while r.read_line(&mut line).map(|n| n > 0).unwrap_or(false) {
        let text = line.trim().to_string();
        line.clear();
        let mut it = text.split_whitespace();
        let (Some(seq), Some(cmd)) = (it.next(), it.next()) else { continue };
        seen.lock().unwrap().push(cmd.to_string());
        if cmd == ignore {
            continue;
        }
        let needs_arm = !matches!(cmd, "ARM" | "DIS" | "STOP" | "RC");
        let reply = if needs_arm && !armed {
            format!("ACK {seq} ERR {}", if stopped { "stopped: send ARM" } else { "disarmed: send ARM" })
        } else {
            match cmd {
                "ARM" => (armed, stopped) = (true, false),
                "DIS" => (armed, stopped) = (false, true),
                "IS" => speed = speed % 3 + 1,
                "PCK" => holding = true,
                "DRP" => holding = false,
                "RC" => cam = (cam + 45) % 360,
                _ => {}
            }
            format!("ACK {seq} OK {} {} {speed} {} {cam}", armed as u8, stopped as u8, holding as u8)
        };
        writeln!(out, "{reply}").unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_drives_the_board_and_stops_it_when_the_link_goes_quiet() {
    let (master, slave) = pty();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let s2 = Arc::clone(&seen);
    std::thread::spawn(move || board(master, s2, "DRP"));
    let bridge = facepilot_robot::start(&slave, 115_200, ServerConfig::new(vec!["bot".into()])).await.unwrap();
    let addr = format!("127.0.0.1:{}", bridge.server.ports[0].tcp);
    {
        let mut c = Client::start(ClientConfig::new(addr.clone(), "t", "bot"));
        let (ack, _) = c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Rejected);
        assert!(ack.reason.unwrap().contains("disarmed"));
        let (ack, _) = c.send_and_wait(Command::Arm, Duration::from_secs(2)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Executed);
        assert!(ack.state.armed);
        let (ack, _) = c.send_and_wait(Command::RotateCamera, Duration::from_secs(2)).await.unwrap();
        assert!((ack.state.camera_yaw - 45f32.to_radians()).abs() < 1e-5);
        // A board that does not answer: the ack says so instead of hanging.
        let (ack, _) = c.send_and_wait(Command::Drop, Duration::from_secs(3)).await.unwrap();
        assert_eq!(ack.status, AckStatus::Rejected);
        assert!(ack.reason.unwrap().contains("did not answer"), "board timeout reported");
        c.send_and_wait(Command::Forward, Duration::from_secs(2)).await.unwrap();
    } // the client leaves while the robot drives
    tokio::time::sleep(Duration::from_millis(900)).await;
    assert_eq!(*bridge.watchdog_stops.borrow(), 1);
    let seen = seen.lock().unwrap().clone();
    assert_eq!(seen, ["FWD", "ARM", "RC", "DRP", "FWD", "STOP"]);
    bridge.server.shutdown().await;
}

#[tokio::test]
async fn a_missing_serial_port_is_a_clear_error() {
    let e = facepilot_robot::start("/dev/does-not-exist", 9600, ServerConfig::new(vec!["bot".into()]))
        .await
        .err()
        .expect("no such port");
    assert!(e.to_string().contains("/dev/does-not-exist"), "{e}");
}
