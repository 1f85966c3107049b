//! facepilot's demo (DESIGN §7): a synthetic person drives the simulator's course, and the
//! session is scored against what that person really did.
//!
//! Layout, in the order of the demo's data: [`pilot`] (the synthetic user choosing the next
//! gesture from the robot's state, on the course the simulator lays out), [`score`] (the real-time
//! loop's session log against the actor's ground truth: executed, missed, false commands,
//! latencies), [`labelled`] (a labelled recording, a real video say, scored frame by frame and by
//! event), [`stats`] (percentiles, for the summary and the benchmarks).

pub mod labelled;
pub mod pilot;
pub mod score;
pub mod stats;

pub use pilot::Pilot;
pub use score::{Summary, summarise};
