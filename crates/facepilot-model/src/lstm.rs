//! A one-layer bidirectional LSTM with PyTorch's weights, names and gate order (i, f, g, o).

use burn::module::{Module, Param};
use burn::nn::Initializer;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};

use crate::weights::{Named, TensorIo};

/// One direction's weights: `weight_ih [4H, I]`, `weight_hh [4H, H]`, two biases `[4H]`.
#[derive(Module, Debug)]
pub struct LstmDirection {
    /// Input-to-hidden weights.
    pub weight_ih: Param<Tensor<2>>,
    /// Hidden-to-hidden weights.
    pub weight_hh: Param<Tensor<2>>,
    /// Input bias.
    pub bias_ih: Param<Tensor<1>>,
    /// Hidden bias.
    pub bias_hh: Param<Tensor<1>>,
}

/// The outputs of a bidirectional LSTM.
#[derive(Debug, Clone)]
pub struct LstmOutput {
    /// `[B, T, 2H]`: forward then backward hidden states at each step.
    pub output: Tensor<3>,
    /// `[2, B, H]`: final hidden state of each direction (PyTorch's `h_n`).
    pub h_n: Tensor<3>,
    /// `[2, B, H]`: final cell state of each direction (PyTorch's `c_n`).
    pub c_n: Tensor<3>,
}

impl LstmDirection {
    fn new(input: usize, hidden: usize, device: &Device) -> Self {
        let bound = 1.0 / (hidden as f64).sqrt();
        let init = Initializer::Uniform { min: -bound, max: bound };
        Self {
            weight_ih: init.init([4 * hidden, input], device),
            weight_hh: init.init([4 * hidden, hidden], device),
            bias_ih: init.init([4 * hidden], device),
            bias_hh: init.init([4 * hidden], device),
        }
    }

    /// Runs over `x` (`[B, T, I]`) forwards or backwards in time.
    /// Returns the hidden state per step (in input order) and the final `(h, c)`.
    fn run(&self, x: Tensor<3>, reverse: bool) -> (Vec<Tensor<2>>, Tensor<2>, Tensor<2>) {
        let [b, t, i] = x.dims();
        let h4 = self.weight_hh.dims()[0];
        let hidden = h4 / 4;
        let device = x.device();
        // Input projection of every step at once; only the recurrent part is sequential.
        let bias = (self.bias_ih.val() + self.bias_hh.val()).unsqueeze_dim(0);
        let xw = (x.reshape([b * t, i]).matmul(self.weight_ih.val().transpose()) + bias).reshape([b, t, h4]);
        let w_hh_t = self.weight_hh.val().transpose(); // [H, 4H]
        let mut h = Tensor::<2>::zeros([b, hidden], &device);
        let mut c = Tensor::<2>::zeros([b, hidden], &device);
        let mut outs: Vec<Option<Tensor<2>>> = vec![None; t];
        for step in 0..t {
            let ti = if reverse { t - 1 - step } else { step };
            let gates = xw.clone().narrow(1, ti, 1).reshape([b, h4]) + h.matmul(w_hh_t.clone()); // [B, 4H]
            let ig = sigmoid(gates.clone().narrow(1, 0, hidden));
            let fg = sigmoid(gates.clone().narrow(1, hidden, hidden));
            let gg = tanh(gates.clone().narrow(1, 2 * hidden, hidden));
            let og = sigmoid(gates.narrow(1, 3 * hidden, hidden));
            c = fg * c + ig * gg;
            h = og * tanh(c.clone());
            outs[ti] = Some(h.clone());
        }
        (outs.into_iter().flatten().collect(), h, c)
    }
}

/// `nn.LSTM(input, hidden, num_layers=1, batch_first=True, bidirectional=True)`.
#[derive(Module, Debug)]
pub struct BiLstm {
    /// `*_l0`.
    pub forward_dir: LstmDirection,
    /// `*_l0_reverse`.
    pub backward_dir: LstmDirection,
}

impl BiLstm {
    /// PyTorch's default initialisation, U(±1/√H).
    pub fn new(input: usize, hidden: usize, device: &Device) -> Self {
        Self {
            forward_dir: LstmDirection::new(input, hidden, device),
            backward_dir: LstmDirection::new(input, hidden, device),
        }
    }

    /// Input size and hidden size per direction.
    pub fn dims(&self) -> (usize, usize) {
        let [h4, i] = self.forward_dir.weight_ih.dims();
        (i, h4 / 4)
    }

    /// # Shapes
    /// - `x`: `[B, T, I]` → output `[B, T, 2H]`, `h_n`/`c_n` `[2, B, H]`
    pub fn forward(&self, x: Tensor<3>) -> LstmOutput {
        let (fw, hf, cf) = self.forward_dir.run(x.clone(), false);
        let (bw, hb, cb) = self.backward_dir.run(x, true);
        let steps: Vec<Tensor<2>> = fw
            .into_iter()
            .zip(bw)
            .map(|(f, b)| Tensor::cat(vec![f, b], 1)) // [B, 2H]
            .collect();
        LstmOutput {
            output: Tensor::stack(steps, 1), // [B, T, 2H]
            h_n: Tensor::stack(vec![hf, hb], 0),
            c_n: Tensor::stack(vec![cf, cb], 0),
        }
    }

    /// Parameter count.
    pub fn num_params(&self) -> usize {
        let (i, h) = self.dims();
        2 * (4 * h * i + 4 * h * h + 8 * h)
    }
}

impl Named for BiLstm {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        for (dir, suffix) in [(&mut self.forward_dir, ""), (&mut self.backward_dir, "_reverse")] {
            let name = |n: &str| {
                let key = format!("{n}_l0{suffix}");
                if prefix.is_empty() { key } else { format!("{prefix}.{key}") }
            };
            io.param(&name("weight_ih"), &mut dir.weight_ih);
            io.param(&name("weight_hh"), &mut dir.weight_hh);
            io.param(&name("bias_ih"), &mut dir.bias_ih);
            io.param(&name("bias_hh"), &mut dir.bias_hh);
        }
    }
}
