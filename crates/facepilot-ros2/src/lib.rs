//! facepilot on ROS 2, over Zenoh (the middleware ROS 2 ships as `rmw_zenoh`): drive any
//! ROS 2 robot from a face, make the simulator a ROS 2 robot, and span a fleet across
//! machines on Zenoh's routers rather than a network layer of our own.
//!
//! Layout, in the order of a command's path: [`teleop`] (our commands → `cmd_vel` twists,
//! discrete commands and gesture events; the control loop's link), [`msg`] (the ROS 2
//! messages and their CDR), [`keys`] (rmw_zenoh's and zenoh-bridge-ros2dds's key expressions,
//! liveliness tokens and attachments), [`session`] (joining Zenoh: endpoints, TLS and
//! authentication off loopback; a node and its publishers), [`sim_bridge`] (the simulator's
//! side: `cmd_vel` and commands in, `odom` and `/tf` out), [`applied`] (our sidecar topics: what the
//! simulator judged, its state).

pub mod applied;
pub mod keys;
pub mod msg;
pub mod session;
pub mod sim_bridge;
pub mod teleop;

pub use keys::KeyStyle;
pub use session::{Mode, Ros2Error, ZenohOptions};
pub use sim_bridge::{SimBridge, SimBridgeOptions};
pub use teleop::{Motion, Planner, Ros2Link, TeleopOptions};
