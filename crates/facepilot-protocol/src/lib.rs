//! facepilot's command link (DESIGN §5).
//!
//! Layout, in the order of a command's path: [`bindings`] (gesture → command profiles, TOML),
//! [`command`] (the vocabulary), [`link`] (what a control loop needs of a transport), [`client`] (hello, seq, heartbeats, reconnect, re-send),
//! [`message`] (the JSON messages), [`frame`] (newline framing over TCP, datagrams over UDP),
//! [`fragment`] (UDP fragmentation and compression), [`error`] (protocol errors → `error`
//! replies), [`server`] (ports, TCP and UDP, heartbeats, state push; a backend moves the
//! robots), [`session`] (exactly-once per `(client, seq)`), [`time`].

pub mod bindings;
pub mod client;
pub mod command;
pub mod error;
pub mod fragment;
pub mod frame;
pub mod link;
pub mod message;
pub mod server;
pub mod session;
pub mod time;

pub use bindings::Profile;
pub use client::{Client, ClientConfig, ClientEvent};
pub use command::Command;
pub use error::ProtocolError;
pub use link::CommandLink;
pub use message::{Ack, AckStatus, Message, Pose, RobotState};
pub use server::{BackendRequest, Execution, RunningServer, ServerConfig, serve};
pub use time::now_us;
