//! facepilot's command link (DESIGN §5).
//!
//! Layout: [`command`] (the vocabulary), [`bindings`] (gesture → command profiles, TOML),
//! [`message`] (the JSON messages), [`error`] (protocol errors → `error` replies), [`frame`]
//! (newline framing over TCP, datagrams over UDP), [`fragment`] (UDP fragmentation and
//! compression), [`session`] (exactly-once per `(client, seq)`), [`server`] (ports, sessions,
//! heartbeats, state push; a backend moves the robots), [`client`] (hello, seq, heartbeats,
//! reconnect, re-send), [`time`].

pub mod bindings;
pub mod client;
pub mod command;
pub mod error;
pub mod fragment;
pub mod frame;
pub mod message;
pub mod server;
pub mod session;
pub mod time;

pub use bindings::Profile;
pub use client::{Client, ClientConfig, ClientEvent};
pub use command::Command;
pub use error::ProtocolError;
pub use message::{Ack, AckStatus, Message, Pose, RobotState};
pub use server::{BackendRequest, Execution, RunningServer, ServerConfig, serve};
pub use time::now_us;
