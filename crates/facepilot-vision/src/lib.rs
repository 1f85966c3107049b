//! facepilot's real-time path (DESIGN §7): frames → face → streaming recognizer → events.
//!
//! Layout, in the order a frame takes: [`source`] (frame sources and recordings; [`camera`]
//! behind the `camera` feature; [`video`] files through ffmpeg, [`video_writer`] writing them),
//! [`face`] (detector, tracker, crop; [`face_mesh`], MediaPipe's 468 points; [`mesh_input`], its
//! lines over the crop's luminance, for a model trained on them), [`stream`] (the windowed
//! recognizer over cached frame features; [`reader`], a model and its partner over it),
//! [`calibrate`] (thresholds raised from the user's resting face), [`events`] (thresholds, voting, tap/hold, cool-down, face-lost), [`pipeline`]
//! (one frame through all of it), [`live`] (the real-time loop: pipeline → commands over the
//! link, acks back, the session's log), [`monitor`] (the live state a window shows),
//! [`stop_button`] (the emergency stop that does not depend on the face),
//! [`trace`] (per-frame probabilities as CSV, for tuning a profile), [`recorder`] (the session
//! as MCAP, its channels in [`mcap_topics`]) and [`replay`] (an MCAP session played as a camera).

pub mod blazeface;
pub mod calibrate;
pub mod camera;
pub mod events;
pub mod face;
pub mod face_mesh;
pub mod labels;
pub mod live;
pub mod mcap_topics;
pub mod mesh_input;
pub mod monitor;
pub mod pipeline;
pub mod reader;
pub mod recorder;
pub mod replay;
pub mod source;
pub mod stop_button;
pub mod stream;
pub mod trace;
pub mod video;
pub mod video_writer;

pub use events::{Event, EventEngine};
pub use live::{LiveError, LoopOptions, SessionLog, Steer, run_loop, wait_connected};
pub use monitor::Monitor;
pub use pipeline::{FaceMode, FrameOutput, Pipeline};
pub use source::{Frame, FrameSource, Pace, SourceError, SourceOptions};
pub use stop_button::StopButton;
