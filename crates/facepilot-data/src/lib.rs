//! facepilot's face-gesture data (DESIGN §4).
//!
//! Layout, in the order of the data's path: [`rng`] (seeded, portable), [`face`] (a subject's
//! identity and a frame's expression), [`render`] (the rasterizer: lighting, clutter, the
//! face's surface, noise, blur), [`clip`] (a gesture over time), [`generate`] (the
//! FaceGest-style folder writer behind `facepilot gen`), [`dataset`] (the folder loader, its
//! frames in [`natural`] order),
//! [`split`] (stratified and subject-independent k-fold), [`augment`] (training's random
//! augmentation), [`actor`] (the live synthetic actor), [`recording`] (the `--record` file
//! format, read as untrusted input). The classes and the network's input
//! are `facepilot-gestures`'.

pub mod actor;
pub mod augment;
pub mod clip;
pub mod dataset;
pub mod face;
pub mod generate;
pub mod natural;
pub mod recording;
pub mod render;
pub mod rng;
pub mod split;

pub use clip::ClipSpec;
