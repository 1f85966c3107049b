//! facepilot's physical robot: the command link served over a serial line to a microcontroller
//! board (the paper used an ATmega32U4).
//!
//! Layout, in the order of a command's path: [`bridge`] (the protocol server's backend: commands
//! become board lines, the board's acks become acks; the serial threads), [`board`] (the line
//! protocol), [`emulator`] (the firmware's own state machine, `board_logic.c`, compiled for
//! the host); the board's sketch is `firmware/facepilot_board/`.

pub mod board;
pub mod bridge;
pub mod emulator;

pub use bridge::{Bridge, BridgeError, LineHealth, start};
pub use emulator::BoardEmulator;
