//! facepilot's robot simulator (DESIGN §6).
//!
//! Layout: [`arena`] (layout and courses), [`robot`] (a robot's command state machine),
//! [`world`] (rapier3d bodies, forces, gripper, watchdog, fixed 120 Hz step), [`course`]
//! (gates and lap timer), [`server`] (the world behind facepilot-protocol's server, paced to
//! real time).

pub mod arena;
pub mod course;
pub mod robot;
pub mod server;
pub mod world;

pub use arena::Arena;
pub use world::{Snapshot, World};
