//! A linear layer stored as PyTorch stores it (`weight [out, in]`, `bias [out]`).

use burn::module::{Module, Param};
use burn::nn::Initializer;
use burn::prelude::*;

use crate::weights::{Named, TensorIo, join};

/// `y = x Wᵀ + b`, PyTorch layout, PyTorch default initialisation.
#[derive(Module, Debug)]
pub struct Linear {
    /// `[out, in]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`, if the layer has a bias.
    pub bias: Option<Param<Tensor<1>>>,
}

impl Linear {
    /// A layer `d_in → d_out`; U(±1/√d_in) as `nn.Linear`.
    pub fn new(d_in: usize, d_out: usize, bias: bool, device: &Device) -> Self {
        let bound = 1.0 / (d_in as f64).sqrt();
        let init = Initializer::Uniform { min: -bound, max: bound };
        Self { weight: init.init([d_out, d_in], device), bias: bias.then(|| init.init([d_out], device)) }
    }

    /// Input and output sizes.
    pub fn dims(&self) -> (usize, usize) {
        let [o, i] = self.weight.dims();
        (i, o)
    }

    /// # Shapes
    /// - `x`: `[N, in]` → `[N, out]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let y = x.matmul(self.weight.val().transpose());
        match &self.bias {
            Some(b) => y + b.val().unsqueeze_dim(0),
            None => y,
        }
    }

    /// # Shapes
    /// - `x`: `[B, T, in]` → `[B, T, out]`
    pub fn forward3(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, i] = x.dims();
        let (_, o) = self.dims();
        self.forward(x.reshape([b * t, i])).reshape([b, t, o])
    }

    /// Parameter count.
    pub fn num_params(&self) -> usize {
        let (i, o) = self.dims();
        i * o + if self.bias.is_some() { o } else { 0 }
    }
}

impl Named for Linear {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        io.param(&join(prefix, "weight"), &mut self.weight);
        if let Some(b) = &mut self.bias {
            io.param(&join(prefix, "bias"), b);
        }
    }
}
