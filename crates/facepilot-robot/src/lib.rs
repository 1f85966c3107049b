//! facepilot's physical robot: the command link served over a serial line to a microcontroller
//! board (the paper used an ATmega32U4).
//!
//! Layout, in the order of a command's path: [`bridge`] (the protocol server's backend: commands
//! become board lines, the board's acks become acks), [`board`] (the line protocol); the board's
//! sketch is `firmware/facepilot_board/`.

pub mod board;
pub mod bridge;

pub use bridge::{Bridge, BridgeError, start};
