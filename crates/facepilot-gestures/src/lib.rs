//! What every part of facepilot agrees on, with no dependencies, so that the model, the data,
//! the link and the real-time path share one copy.
//!
//! Layout, in the order a frame takes: [`classes`] (the gesture classes of DESIGN §2 and the
//! label swap a horizontal flip implies), [`preprocess`] (a square crop resized to the model's
//! side, ImageNet normalisation), [`exposure`] (the crop brightened or darkened into the range
//! of our drawn faces, a model's `exposure`), [`warp`] (the same geometric and photometric change for every
//! frame of a clip: training's augmentation and inference's extra views), [`npy`] (clips as
//! NumPy arrays, for `predict` and the parity tests).

pub mod classes;
pub mod exposure;
pub mod npy;
pub mod preprocess;
pub mod warp;

pub use classes::{CLASSES, CUSTOM_GESTURES, class_id, gesture_id, gesture_name, mirrored};
pub use exposure::expose;
pub use npy::{NpyArray, NpyError};
pub use preprocess::{LUMA, MEAN, STD, Square, crop_resize, normalise_into};
pub use warp::Augment;
