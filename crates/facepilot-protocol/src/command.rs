//! The command vocabulary (DESIGN §2): what a robot can be told to do.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A robot command, as it appears on the wire (`"FWD"`, `"ARM"`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Command {
    /// Drive forward at the current speed.
    #[serde(rename = "FWD")]
    Forward,
    /// Drive backward at the current speed.
    #[serde(rename = "BWD")]
    Backward,
    /// Increase the speed one level (1–3, wraps to 1).
    #[serde(rename = "IS")]
    IncreaseSpeed,
    /// Turn left by the turn step.
    #[serde(rename = "LT")]
    TurnLeft,
    /// Turn right by the turn step.
    #[serde(rename = "RT")]
    TurnRight,
    /// Enable the motors; clears a `DIS` latch.
    #[serde(rename = "ARM")]
    Arm,
    /// Halt now and disable the motors, latched until `ARM`.
    #[serde(rename = "DIS")]
    Disarm,
    /// Pick the nearest object in front, within reach.
    #[serde(rename = "PCK")]
    Pick,
    /// Drop the held object.
    #[serde(rename = "DRP")]
    Drop,
    /// Rotate the robot's camera by the camera step.
    #[serde(rename = "RC")]
    RotateCamera,
    /// Halt motion, stay armed (watchdog, face lost, keyboard, CLI).
    #[serde(rename = "STOP")]
    Stop,
}

impl Command {
    /// Every command, in DESIGN order.
    pub const ALL: [Command; 11] = [
        Command::Forward,
        Command::Backward,
        Command::IncreaseSpeed,
        Command::TurnLeft,
        Command::TurnRight,
        Command::Arm,
        Command::Disarm,
        Command::Pick,
        Command::Drop,
        Command::RotateCamera,
        Command::Stop,
    ];

    /// The wire name.
    pub fn code(self) -> &'static str {
        match self {
            Command::Forward => "FWD",
            Command::Backward => "BWD",
            Command::IncreaseSpeed => "IS",
            Command::TurnLeft => "LT",
            Command::TurnRight => "RT",
            Command::Arm => "ARM",
            Command::Disarm => "DIS",
            Command::Pick => "PCK",
            Command::Drop => "DRP",
            Command::RotateCamera => "RC",
            Command::Stop => "STOP",
        }
    }

    /// How the link treats it (DESIGN §5).
    pub fn kind(self) -> CommandKind {
        match self {
            Command::Forward | Command::Backward => CommandKind::Motion,
            Command::Stop => CommandKind::Safety,
            _ => CommandKind::Discrete,
        }
    }
}

/// How the link delivers a command (DESIGN §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// `FWD`, `BWD`: a set-point of the robot's motion. Never replayed late (a late `FWD` is
    /// worse than none): not re-sent, dropped while the link is down, and refused by the robot
    /// as stale when a newer command of the same client arrived first.
    Motion,
    /// `ARM`, `DIS`, `PCK`, `DRP`, `IS`, `RC`, turns: re-sent up to 3 times until acked, and
    /// kept while the link is down; applied once, whenever it arrives.
    Discrete,
    /// `STOP`: re-sent until acked, however long that takes, queued while the link is down and
    /// sent first on reconnect; never stale, always applied.
    Safety,
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// A command name that is not in the vocabulary.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown command `{0}` (known: FWD BWD IS LT RT ARM DIS PCK DRP RC STOP)")]
pub struct UnknownCommand(pub String);

impl FromStr for Command {
    type Err = UnknownCommand;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let up = s.trim().to_ascii_uppercase();
        Command::ALL.into_iter().find(|c| c.code() == up).ok_or_else(|| UnknownCommand(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_through_json_and_text() {
        for c in Command::ALL {
            let j = serde_json::to_string(&c).unwrap();
            assert_eq!(j, format!("\"{}\"", c.code()));
            assert_eq!(serde_json::from_str::<Command>(&j).unwrap(), c);
            assert_eq!(c.code().parse::<Command>().unwrap(), c);
        }
        assert!("JUMP".parse::<Command>().is_err());
    }

    #[test]
    fn stop_is_a_safety_command_not_a_motion_set_point() {
        assert_eq!(Command::Stop.kind(), CommandKind::Safety);
        assert_eq!(Command::Forward.kind(), CommandKind::Motion);
        assert_eq!(Command::Backward.kind(), CommandKind::Motion);
        assert_eq!(Command::Disarm.kind(), CommandKind::Discrete);
        assert_eq!(Command::ALL.iter().filter(|c| c.kind() == CommandKind::Discrete).count(), 8);
    }
}
