//! Convolution + BatchNorm (+ ReLU): the unit GhostNet is built of, and its inference folding.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::weights::{Named, TensorIo, join};

/// A bias-free convolution followed by BatchNorm (eps 1e-5) and an optional ReLU.
///
/// After [`ConvBn::fold`] the BatchNorm lives in the convolution's weight and bias, which is
/// what inference runs; the folded form cannot be trained or saved under PyTorch names.
#[derive(Module, Debug)]
pub struct ConvBn {
    /// The convolution (padding k/2, symmetric).
    pub conv: Conv2d,
    /// The BatchNorm; `None` once folded into `conv`.
    pub bn: Option<BatchNorm>,
    /// Whether a ReLU follows.
    pub relu: bool,
    /// PyTorch's `num_batches_tracked`, kept so that a load/save round trip is exact.
    pub batches_tracked: i64,
}

/// Shape of one [`ConvBn`].
#[derive(Debug, Clone, Copy)]
pub struct ConvBnSpec {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Square kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Groups (`c_in` for depthwise).
    pub groups: usize,
    /// Whether a ReLU follows.
    pub relu: bool,
}

impl ConvBnSpec {
    /// A dense convolution.
    pub fn dense(c_in: usize, c_out: usize, kernel: usize, stride: usize, relu: bool) -> Self {
        Self { c_in, c_out, kernel, stride, groups: 1, relu }
    }

    /// A depthwise convolution (one filter per channel; `c_out` a multiple of `c_in`).
    pub fn depthwise(c_in: usize, c_out: usize, kernel: usize, stride: usize, relu: bool) -> Self {
        Self { c_in, c_out, kernel, stride, groups: c_in, relu }
    }

    /// Builds it with PyTorch's default initialisation.
    pub fn init(&self, device: &Device) -> ConvBn {
        let p = self.kernel / 2;
        let conv = Conv2dConfig::new([self.c_in, self.c_out], [self.kernel, self.kernel])
            .with_stride([self.stride, self.stride])
            .with_groups(self.groups)
            .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
            .with_bias(false)
            .init(device);
        ConvBn { conv, bn: Some(BatchNormConfig::new(self.c_out).init(device)), relu: self.relu, batches_tracked: 0 }
    }

    /// Multiply-adds for an `h × w` input; returns them with the output size.
    pub fn macs(&self, h: usize, w: usize) -> (u64, usize, usize) {
        let p = self.kernel / 2;
        let ho = (h + 2 * p - self.kernel) / self.stride + 1;
        let wo = (w + 2 * p - self.kernel) / self.stride + 1;
        let per_out = (self.c_in / self.groups) * self.kernel * self.kernel;
        ((self.c_out * per_out * ho * wo) as u64, ho, wo)
    }
}

impl ConvBn {
    /// # Shapes
    /// - `x`: `[N, c_in, H, W]` → `[N, c_out, H/stride, W/stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut y = self.conv.forward(x);
        if let Some(bn) = &self.bn {
            y = bn.forward(y);
        }
        if self.relu { relu(y) } else { y }
    }

    /// Folds BatchNorm into the convolution: `w' = w·γ/σ`, `b' = β − μ·γ/σ`, σ = √(var + ε).
    pub fn fold(mut self) -> Self {
        let Some(bn) = self.bn.take() else {
            return self;
        };
        let scale = bn.gamma.val() / bn.running_var.value_sync().add_scalar(bn.epsilon).sqrt();
        let bias = bn.beta.val() - bn.running_mean.value_sync() * scale.clone();
        let c_out = scale.dims()[0];
        let w = self.conv.weight.val() * scale.reshape([c_out as i32, 1, 1, 1]);
        self.conv.weight = Param::from_tensor(w);
        self.conv.bias = Some(Param::from_tensor(bias));
        self
    }

    /// Walks the tensors with PyTorch names: the conv at `conv`, the BatchNorm at `bn`.
    pub fn walk_as<V: TensorIo>(&mut self, conv: &str, bn: &str, io: &mut V) {
        io.param(&join(conv, "weight"), &mut self.conv.weight);
        if let Some(b) = &mut self.conv.bias {
            io.param(&join(conv, "bias"), b);
        }
        if let Some(norm) = &mut self.bn {
            io.param(&join(bn, "weight"), &mut norm.gamma);
            io.param(&join(bn, "bias"), &mut norm.beta);
            io.running(&join(bn, "running_mean"), &mut norm.running_mean);
            io.running(&join(bn, "running_var"), &mut norm.running_var);
            io.counter(&join(bn, "num_batches_tracked"), &mut self.batches_tracked);
        }
    }
}

impl Named for ConvBn {
    /// As a PyTorch `Sequential(conv, bn, act)`: `prefix.0` and `prefix.1`.
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.walk_as(&join(prefix, "0"), &join(prefix, "1"), io);
    }
}
