//! Parameter and multiply-add counts, computed from the layer shapes.

use burn::module::{Param, RunningState};
use burn::prelude::*;
use serde::Serialize;

use crate::config::{GbaConfig, feature_channels};
use crate::gba::Gba;
use crate::ghostnet::GhostNetDims;
use crate::weights::{Named, TensorIo};

/// Counts trainable elements (not BatchNorm running statistics).
#[derive(Default)]
struct ParamCounter(usize);

impl TensorIo for ParamCounter {
    fn param<const D: usize>(&mut self, _: &str, param: &mut Param<Tensor<D>>) {
        self.0 += param.shape().num_elements();
    }
    fn running(&mut self, _: &str, _: &mut RunningState<Tensor<1>>) {}
    fn counter(&mut self, _: &str, _: &mut i64) {}
}

fn count<M: Named>(m: &mut M) -> usize {
    let mut c = ParamCounter::default();
    m.walk("", &mut c);
    c.0
}

/// Parameters per part of the network.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ParamCounts {
    /// GhostNet backbone.
    pub backbone: usize,
    /// Spatial attention conv.
    pub spatial_attn: usize,
    /// Projection.
    pub proj: usize,
    /// BiLSTM.
    pub lstm: usize,
    /// Temporal attention.
    pub temporal_attn: usize,
    /// Classifier.
    pub fc: usize,
    /// All of them.
    pub total: usize,
}

impl ParamCounts {
    /// Counts the parameters of a network.
    pub fn of(net: &Gba) -> Self {
        let mut n = net.clone();
        let backbone = count(&mut n.backbone);
        let spatial_attn = count(&mut n.spatial_attn);
        let proj = count(&mut n.proj);
        let lstm = count(&mut n.lstm);
        let temporal_attn = count(&mut n.temporal_attn);
        let fc = count(&mut n.fc);
        Self {
            backbone,
            spatial_attn,
            proj,
            lstm,
            temporal_attn,
            fc,
            total: backbone + spatial_attn + proj + lstm + temporal_attn + fc,
        }
    }
}

/// Multiply-adds (one multiply-add = 1) of conv, linear and LSTM layers.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MacCounts {
    /// Input side in pixels.
    pub image_size: usize,
    /// Frames per clip.
    pub frames: usize,
    /// Backbone, one frame (conv only).
    pub backbone_per_frame: u64,
    /// `frame_features`, one frame (backbone + spatial attention + projection).
    pub features_per_frame: u64,
    /// `classify` on one window (BiLSTM + temporal attention + classifier).
    pub classify_per_clip: u64,
    /// The whole clip: `frames` × features + classify.
    pub per_clip: u64,
}

impl MacCounts {
    /// Counts for a config at `image_size` and `frames`.
    pub fn of(config: &GbaConfig, image_size: usize, frames: usize) -> Self {
        let (backbone, h, w) = GhostNetDims::new(config.width).macs(image_size, image_size);
        let c = feature_channels(config.width) as u64;
        let (p, hid, a, k, t) = (
            config.proj_dim as u64,
            config.hidden as u64,
            config.attn_dim as u64,
            config.num_classes as u64,
            frames as u64,
        );
        let spatial = c * (h * w) as u64;
        let features = backbone + spatial + c * p;
        let lstm = 2 * t * 4 * hid * (p + hid);
        let temporal = t * (2 * hid * a + a);
        let classify = lstm + temporal + 2 * hid * k;
        Self {
            image_size,
            frames,
            backbone_per_frame: backbone,
            features_per_frame: features,
            classify_per_clip: classify,
            per_clip: t * features + classify,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_agree_with_the_reference() {
        let device = Device::flex();
        let cfg = GbaConfig::new().with_num_classes(10);
        let net = Gba::new(&cfg, &device).unwrap();
        let p = ParamCounts::of(&net);
        assert_eq!(p.backbone, 2_671_428);
        assert_eq!(p.total, 3_349_263);
        let m = MacCounts::of(&cfg, 224, 8);
        assert_eq!((m.backbone_per_frame as f64 / 1e5).round() / 10.0, 138.6);
        assert_eq!((m.per_clip as f64 / 1e6).round() / 1e3, 1.115);
        let m112 = MacCounts::of(&cfg, 112, 8);
        assert_eq!((m112.backbone_per_frame as f64 / 1e5).round() / 10.0, 39.1);
    }
}
