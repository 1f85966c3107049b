//! The two attentions of GBA: spatial (which pixels of a frame) and temporal (which frames).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softmax, tanh};

use crate::linear::Linear;
use crate::weights::{Named, TensorIo, join};

/// `a = sigmoid(conv1x1_{C→1}(f))`, `g = mean_hw(f · a)`.
#[derive(Module, Debug)]
pub struct SpatialAttention {
    /// The 1×1 conv C → 1 with bias (`spatial_attn`).
    pub conv: Conv2d,
}

impl SpatialAttention {
    /// PyTorch's default initialisation.
    pub fn new(channels: usize, device: &Device) -> Self {
        Self { conv: Conv2dConfig::new([channels, 1], [1, 1]).init(device) }
    }

    /// The attention map.
    ///
    /// # Shapes
    /// - `fmap`: `[N, C, h, w]` → `[N, 1, h, w]`
    pub fn weights(&self, fmap: Tensor<4>) -> Tensor<4> {
        sigmoid(self.conv.forward(fmap))
    }

    /// Attention-weighted global average pool.
    ///
    /// # Shapes
    /// - `fmap`: `[N, C, h, w]`, `attn`: `[N, 1, h, w]` → `[N, C]`
    pub fn pool(fmap: Tensor<4>, attn: Tensor<4>) -> Tensor<2> {
        let [n, c, h, w] = fmap.dims();
        (fmap * attn).reshape([n, c, h * w]).mean_dim(2).reshape([n, c])
    }
}

impl Named for SpatialAttention {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        io.param(&join(prefix, "weight"), &mut self.conv.weight);
        if let Some(b) = &mut self.conv.bias {
            io.param(&join(prefix, "bias"), b);
        }
    }
}

/// `e_t = vᵀ tanh(W h_t + b)`, `α = softmax_t(e)`, `context = Σ α_t h_t`.
#[derive(Module, Debug)]
pub struct TemporalAttention {
    /// `W` (with bias).
    pub w: Linear,
    /// `v` (no bias).
    pub v: Linear,
}

impl TemporalAttention {
    /// PyTorch's default initialisation.
    pub fn new(in_dim: usize, attn_dim: usize, device: &Device) -> Self {
        Self { w: Linear::new(in_dim, attn_dim, true, device), v: Linear::new(attn_dim, 1, false, device) }
    }

    /// # Shapes
    /// - `h`: `[B, T, D]` → context `[B, D]`, weights α `[B, T]`
    pub fn forward(&self, h: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, t, d] = h.dims();
        let e = self.v.forward3(tanh(self.w.forward3(h.clone()))).reshape([b, t]); // [B, T]
        let alpha = softmax(e, 1);
        let context = (h * alpha.clone().unsqueeze_dim(2)).sum_dim(1).reshape([b, d]); // [B, D]
        (context, alpha)
    }
}

impl Named for TemporalAttention {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.w.walk(&join(prefix, "W"), io);
        self.v.walk(&join(prefix, "v"), io);
    }
}
