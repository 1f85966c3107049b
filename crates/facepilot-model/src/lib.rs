//! The GhostNet-BiLSTM-Attention (GBA) facial-gesture network on burn.
//!
//! Layout: [`config`] (hyper-parameters, GhostNet's table), [`conv_bn`] and [`ghost`] (the
//! building blocks), [`ghostnet`] (the backbone), [`attention`], [`lstm`], [`linear`], [`gba`]
//! (the network, `frame_features` + `classify`), [`weights`] (safetensors with PyTorch/timm
//! names), [`stats`] (parameters and MACs), [`npy`] (NumPy arrays), [`infer`] (inference
//! helpers on plain `f32` buffers).

pub mod attention;
pub mod config;
pub mod conv_bn;
pub mod engine;
pub mod error;
pub mod gba;
pub mod ghost;
pub mod ghostnet;
pub mod infer;
pub mod linear;
pub mod lstm;
pub mod npy;
pub mod stats;
pub mod weights;

pub use config::{GESTURES_11, GbaConfig};
pub use error::{ModelError, Result};
pub use gba::{Gba, GbaTrace};
pub use npy::NpyArray;
pub use stats::{MacCounts, ParamCounts};
