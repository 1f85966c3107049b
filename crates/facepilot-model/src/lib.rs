//! The GhostNet-BiLSTM-Attention (GBA) facial-gesture network on burn.
//!
//! Layout, in the order of a frame's path: [`config`] (hyper-parameters, GhostNet's table, the
//! views inference reads), [`conv_bn`] and [`ghost`] (the building blocks), [`ghostnet`] (the
//! backbone), [`attention`], [`linear`], [`lstm`], [`gba`] (the network, `frame_features` +
//! `classify`), [`weights`] (safetensors with PyTorch/timm names), [`folder`] (model folders:
//! weights with `config.json`), [`luma_stem`] (an RGB network's stem for the luma-and-mesh
//! input), [`engine`] (the fast per-frame path on plain `f32` buffers), [`infer`] (inference
//! helpers, the views' readout), [`stats`] (parameters and MACs), [`error`].

pub mod attention;
pub mod config;
pub mod conv_bn;
pub mod engine;
pub mod error;
pub mod folder;
pub mod gba;
pub mod ghost;
pub mod ghostnet;
pub mod infer;
pub mod linear;
pub mod lstm;
pub mod luma_stem;
pub mod stats;
pub mod weights;

pub use config::{GESTURES_11, GbaConfig, INPUT_LUMA_MESH};
pub use error::{ModelError, Result};
pub use gba::{Gba, GbaTrace};
pub use stats::{MacCounts, ParamCounts};
