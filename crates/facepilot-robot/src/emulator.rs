//! The board, emulated on the host by the firmware's own state machine (`board_logic.c`,
//! compiled by this crate's build script): what the bridge's tests talk to over a
//! pseudo-terminal, and a board to try the bridge with before there is one.

use std::ffi::{CStr, c_char, c_int, c_ulong};
use std::time::Instant;

/// `BoardLogic` of `board_logic.h`, field for field.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
struct BoardLogic {
    armed: bool,
    stopped: bool,
    holding: bool,
    speed_level: u8,
    camera_deg: c_int,
    motion: c_int,
    turn_until: c_ulong,
    turn_dir: c_int,
    last_line: c_ulong,
}

unsafe extern "C" {
    fn board_init(b: *mut BoardLogic, now_ms: c_ulong);
    fn board_handle(b: *mut BoardLogic, line: *mut c_char, now_ms: c_ulong, reply: *mut c_char, size: c_int) -> c_int;
    fn board_tick(b: *mut BoardLogic, now_ms: c_ulong);
}

/// The board's state as the emulator has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emulated {
    /// Motors enabled.
    pub armed: bool,
    /// DIS latched.
    pub stopped: bool,
    /// Gripper closed.
    pub holding: bool,
    /// 1–3.
    pub speed_level: u8,
    /// Camera servo, degrees.
    pub camera_deg: i32,
    /// −1 backward, 0 idle, +1 forward.
    pub motion: i32,
}

/// A board running the firmware's logic, on the host's clock.
#[derive(Debug)]
pub struct BoardEmulator {
    logic: BoardLogic,
    started: Instant,
}

impl Default for BoardEmulator {
    fn default() -> Self {
        Self::new()
    }
}

impl BoardEmulator {
    /// A board just booted.
    pub fn new() -> Self {
        let mut logic = BoardLogic::default();
        // SAFETY: `logic` is a valid BoardLogic; board_init only writes it.
        unsafe { board_init(&mut logic, 0) };
        Self { logic, started: Instant::now() }
    }

    fn now_ms(&self) -> c_ulong {
        self.started.elapsed().as_millis() as c_ulong
    }

    /// The board's greeting at boot.
    pub fn hello(&self) -> &'static str {
        "HELLO facepilot-board 1"
    }

    /// One line received (without its newline): the reply line, if any. Like the sketch, a
    /// line of 31 bytes or more is dropped.
    pub fn handle(&mut self, line: &str) -> Option<String> {
        if line.is_empty() || line.len() >= 32 || line.as_bytes().contains(&0) {
            return None;
        }
        let mut text: Vec<u8> = line.as_bytes().to_vec();
        text.push(0);
        let mut reply = [0u8; 64];
        let now = self.now_ms();
        // SAFETY: both buffers are NUL-terminated and as long as we say; the C code writes at
        // most `size` bytes into `reply`, its NUL included.
        let n = unsafe {
            board_handle(
                &mut self.logic,
                text.as_mut_ptr().cast(),
                now,
                reply.as_mut_ptr().cast(),
                reply.len() as c_int,
            )
        };
        if n <= 0 {
            return None;
        }
        // SAFETY: snprintf left a NUL-terminated string in `reply`.
        let s = unsafe { CStr::from_ptr(reply.as_ptr().cast()) };
        Some(s.to_string_lossy().into_owned())
    }

    /// The board's loop: its own watchdog stops the motion after a second without a line.
    pub fn tick(&mut self) {
        let now = self.now_ms();
        // SAFETY: `logic` is a valid BoardLogic.
        unsafe { board_tick(&mut self.logic, now) };
    }

    /// Its state.
    pub fn state(&self) -> Emulated {
        let l = &self.logic;
        Emulated {
            armed: l.armed,
            stopped: l.stopped,
            holding: l.holding,
            speed_level: l.speed_level,
            camera_deg: l.camera_deg,
            motion: l.motion,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{BoardLine, parse_line};

    #[test]
    fn the_firmware_logic_answers_as_the_line_protocol_says() {
        let mut b = BoardEmulator::new();
        assert_eq!(b.handle("PING").as_deref(), Some("PONG"));
        let refused = b.handle("1 FWD").unwrap();
        assert!(matches!(parse_line(&refused), Ok(BoardLine::Err { seq: 1, .. })), "{refused}");
        assert!(matches!(parse_line(&b.handle("2 ARM").unwrap()), Ok(BoardLine::Ok { seq: 2, state }) if state.armed));
        // The camera wraps at the servo's 180°, as on the board.
        let mut deg = Vec::new();
        for seq in 3..8 {
            if let Ok(BoardLine::Ok { state, .. }) = parse_line(&b.handle(&format!("{seq} RC")).unwrap()) {
                deg.push(state.camera_deg);
            }
        }
        assert_eq!(deg, [45, 90, 135, 0, 45]);
        // DRP with nothing held is refused, as the sketch does.
        assert!(b.handle("9 DRP").unwrap().contains("ERR not holding"));
        assert!(b.handle("10 PCK").unwrap().contains(" OK "));
        assert!(b.handle("11 DRP").unwrap().contains(" OK "));
        assert!(b.handle("12 JUMP").unwrap().contains("ERR unknown command"));
        assert_eq!(b.handle(""), None);
        assert_eq!(b.handle(&"9".repeat(40)), None, "an over-long line is dropped");
        b.handle("13 FWD");
        assert_eq!(b.state().motion, 1);
    }
}
