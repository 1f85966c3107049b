//! facepilot's physical robot: the command link served over a serial line to a microcontroller
//! board (the paper used an ATmega32U4). [`board`] is the line protocol, [`bridge`] the
//! server backend; the board's sketch is `firmware/facepilot_board/`.

pub mod board;
pub mod bridge;

pub use bridge::{Bridge, BridgeError, start};
