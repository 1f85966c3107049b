//! facepilot's real-time path (DESIGN §7): frames → face → streaming recognizer → events.
//!
//! Layout: [`source`] (frame sources and recordings; [`camera`] behind the `camera` feature),
//! [`face`] (detector, tracker, crop), [`stream`] (the windowed recognizer over cached frame
//! features), [`events`] (thresholds, voting, tap/hold, cool-down, face-lost), [`pipeline`]
//! (one frame through all of it), [`monitor`] (the live state a window shows), [`pilot`] (the demo's synthetic user), [`score`] (a session against
//! the ground truth), [`trace`] (per-frame probabilities as CSV, for tuning a profile).

pub mod calibrate;
pub mod camera;
pub mod events;
pub mod face;
pub mod monitor;
pub mod pilot;
pub mod pipeline;
pub mod score;
pub mod source;
pub mod stream;
pub mod trace;

pub use events::{Event, EventEngine};
pub use monitor::Monitor;
pub use pipeline::{FaceMode, FrameOutput, Pipeline};
pub use source::{Frame, FrameSource, Pace, SourceError, SourceOptions};
