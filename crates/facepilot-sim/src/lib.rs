//! facepilot's robot simulator (DESIGN §6).
//!
//! Layout, in the order of a command's path: [`server`] (the world behind facepilot-protocol's
//! server, paced to real time), [`robot`] (a robot's command state machine, angles wrapped
//! once), [`world`] (rapier3d bodies, forces, gripper, watchdog, fixed 120 Hz step), [`arena`]
//! (layout and courses), [`course`] (gates and lap timer).

pub mod arena;
pub mod course;
pub mod robot;
pub mod server;
pub mod world;

pub use arena::Arena;
pub use world::{Snapshot, World};
