//! The line protocol between the bridge and the board (documented in `firmware/README.md`).
//!
//! Host → board, one ASCII line each: `<seq> <CMD>` with CMD one of the wire commands, or
//! `PING`. Board → host: `ACK <seq> OK <armed> <stopped> <speed> <holding> <camera_deg>`,
//! `ACK <seq> ERR <reason…>`, `PONG`, and `HELLO <name> <version>` at boot.

use facepilot_protocol::Command;

/// What the board reports about itself in an `ACK … OK`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BoardState {
    /// Motors enabled.
    pub armed: bool,
    /// DIS latched.
    pub stopped: bool,
    /// 1–3.
    pub speed_level: u8,
    /// Gripper closed on something.
    pub holding: bool,
    /// Camera servo angle, degrees.
    pub camera_deg: i32,
}

/// A line from the board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BoardLine {
    /// A command was executed.
    Ok {
        /// Its seq.
        seq: u32,
        /// The board's state after it.
        state: BoardState,
    },
    /// A command was refused.
    Err {
        /// Its seq.
        seq: u32,
        /// Why.
        reason: String,
    },
    /// Answer to `PING`.
    Pong,
    /// Sent once at boot.
    Hello(String),
}

/// The line that sends `command` as `seq`.
pub fn command_line(seq: u32, command: Command) -> String {
    format!("{seq} {}\n", command.code())
}

/// Parses a board line; `Err` names what is wrong with it.
pub fn parse_line(line: &str) -> Result<BoardLine, String> {
    let mut it = line.split_whitespace();
    match it.next() {
        Some("PONG") => Ok(BoardLine::Pong),
        Some("HELLO") => Ok(BoardLine::Hello(it.collect::<Vec<_>>().join(" "))),
        Some("ACK") => {
            let seq = it.next().and_then(|s| s.parse().ok()).ok_or_else(|| format!("ACK without a seq: {line:?}"))?;
            match it.next() {
                Some("OK") => {
                    let mut num = |what: &str| -> Result<i32, String> {
                        it.next()
                            .and_then(|s| s.parse().ok())
                            .ok_or_else(|| format!("ACK {seq} OK: missing or bad {what} in {line:?}"))
                    };
                    let armed = num("armed")? != 0;
                    let stopped = num("stopped")? != 0;
                    let speed_level = num("speed")?.clamp(1, 3) as u8;
                    let holding = num("holding")? != 0;
                    let camera_deg = num("camera angle")?;
                    Ok(BoardLine::Ok { seq, state: BoardState { armed, stopped, speed_level, holding, camera_deg } })
                }
                Some("ERR") => Ok(BoardLine::Err { seq, reason: it.collect::<Vec<_>>().join(" ") }),
                _ => Err(format!("ACK {seq} is neither OK nor ERR: {line:?}")),
            }
        }
        _ => Err(format!("not a board line: {line:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse() {
        assert_eq!(command_line(7, Command::Forward), "7 FWD\n");
        assert_eq!(
            parse_line("ACK 7 OK 1 0 2 0 45\r").unwrap(),
            BoardLine::Ok {
                seq: 7,
                state: BoardState { armed: true, stopped: false, speed_level: 2, holding: false, camera_deg: 45 }
            }
        );
        assert_eq!(
            parse_line("ACK 8 ERR disarmed: send ARM").unwrap(),
            BoardLine::Err { seq: 8, reason: "disarmed: send ARM".into() }
        );
        assert!(parse_line("ACK x OK").is_err());
        assert!(parse_line("ACK 3 OK 1 0").is_err());
        assert!(parse_line("garbage").is_err());
    }
}
