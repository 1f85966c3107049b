//! facepilot's face-gesture data (DESIGN §4).
//!
//! Layout: [`gestures`] (the classes, the flip's label swap), [`rng`] (seeded, portable),
//! [`face`] (a subject's identity and a frame's expression), [`render`] (the rasterizer:
//! lighting, clutter, noise, blur), [`clip`] (a gesture over time), [`generate`] (the
//! FaceGest-style folder writer behind `facepilot gen`).

pub mod clip;
pub mod face;
pub mod generate;
pub mod gestures;
pub mod render;
pub mod rng;

pub use clip::ClipSpec;
pub use gestures::CLASSES;
