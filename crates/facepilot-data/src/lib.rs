//! facepilot's face-gesture data (DESIGN §4).
//!
//! Layout: [`gestures`] (the classes, the flip's label swap), [`rng`] (seeded, portable),
//! [`face`] (a subject's identity and a frame's expression), [`render`] (the rasterizer:
//! lighting, clutter, noise, blur), [`clip`] (a gesture over time), [`generate`] (the
//! FaceGest-style folder writer behind `facepilot gen`), [`dataset`] (the folder loader),
//! [`split`] (stratified and subject-independent k-fold), [`augment`] (training augmentation), [`preprocess`] (crop, resize, normalise), [`actor`] (the live synthetic actor).

pub mod actor;
pub mod augment;
pub mod clip;
pub mod dataset;
pub mod face;
pub mod generate;
pub mod gestures;
pub mod preprocess;
pub mod render;
pub mod rng;
pub mod split;

pub use clip::ClipSpec;
pub use gestures::CLASSES;
