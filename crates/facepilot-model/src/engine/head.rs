//! The clip head on plain buffers: [`Gba::classify`] (the BiLSTM over a window's frame
//! features, temporal attention, the classifier) without burn. On burn a window of 8 costs
//! ~60 small ops per direction and step, each dispatched and allocated; the streaming
//! recognizer runs it once per view per frame, so it cost as much as a frame's features.
//!
//! Each direction's input gates for all T steps are one matrix product; a step then adds
//! `W_hh · h` and applies the gates in one pass (PyTorch's gate order: i, f, g, o).

use crate::gba::Gba;
use crate::infer::values;
use crate::linear::Linear;
use crate::lstm::LstmDirection;

use super::kernels::{axpy, dot, matvec, pointwise};

/// One LSTM direction, biases summed.
#[derive(Debug, Clone)]
struct Direction {
    /// `[4H, in]`.
    w_ih: Vec<f32>,
    /// `W_hh` transposed, `[H, 4H]`: a step adds `h[j] · row j`, with no sums across lanes.
    w_hh_t: Vec<f32>,
    /// `b_ih + b_hh`, `[4H]`.
    bias: Vec<f32>,
}

impl Direction {
    fn new(d: &LstmDirection) -> Self {
        let bias = values(d.bias_ih.val()).iter().zip(values(d.bias_hh.val())).map(|(a, b)| a + b).collect();
        let [h4, hidden] = d.weight_hh.dims();
        let w_hh = values(d.weight_hh.val());
        let mut w_hh_t = vec![0.0f32; h4 * hidden];
        for (g, row) in w_hh.chunks_exact(hidden).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                w_hh_t[j * h4 + g] = v;
            }
        }
        Self { w_ih: values(d.weight_ih.val()), w_hh_t, bias }
    }

    /// Hidden states of every step, `out[t · stride + offset ..][..H]`, running backwards
    /// over time if `reverse`. `xt` is the input transposed, `[in, T]`.
    fn run(&self, xt: &[f32], t: usize, reverse: bool, out: &mut [f32], stride: usize, offset: usize) {
        let h4 = self.bias.len();
        let hidden = h4 / 4;
        let input = xt.len() / t;
        // `[4H, T]`: every step's input gates at once.
        let mut xw = vec![0.0f32; h4 * t];
        pointwise(xt, t, input, &self.w_ih, &self.bias, false, &mut xw);
        let mut h = vec![0.0f32; hidden];
        let mut c = vec![0.0f32; hidden];
        let mut gates = vec![0.0f32; h4];
        for step in 0..t {
            let ti = if reverse { t - 1 - step } else { step };
            for (g, gate) in gates.iter_mut().enumerate() {
                *gate = xw[g * t + ti];
            }
            for (&hj, row) in h.iter().zip(self.w_hh_t.chunks_exact(h4)) {
                axpy(&mut gates, hj, row);
            }
            let (i, rest) = gates.split_at(hidden);
            let (f, rest) = rest.split_at(hidden);
            let (g, o) = rest.split_at(hidden);
            for j in 0..hidden {
                c[j] = sigmoid(f[j]) * c[j] + sigmoid(i[j]) * g[j].tanh();
                h[j] = sigmoid(o[j]) * c[j].tanh();
            }
            out[ti * stride + offset..][..hidden].copy_from_slice(&h);
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// A linear layer's weights and bias (zeros if it has none).
fn linear(l: &Linear) -> (Vec<f32>, Vec<f32>) {
    let [out, _] = l.weight.dims();
    (values(l.weight.val()), l.bias.as_ref().map(|b| values(b.val())).unwrap_or_else(|| vec![0.0; out]))
}

/// [`Gba::classify`] for one window.
#[derive(Debug, Clone)]
pub struct ClipHead {
    forward: Direction,
    backward: Direction,
    input: usize,
    hidden: usize,
    attn_w: Vec<f32>,
    attn_b: Vec<f32>,
    attn_v: Vec<f32>,
    attn_dim: usize,
    fc_w: Vec<f32>,
    fc_b: Vec<f32>,
    classes: usize,
}

impl ClipHead {
    /// Copies the head of a network.
    pub fn new(net: &Gba) -> Self {
        let (input, hidden) = net.lstm.dims();
        let (attn_w, attn_b) = linear(&net.temporal_attn.w);
        let (attn_v, _) = linear(&net.temporal_attn.v);
        let (fc_w, fc_b) = linear(&net.fc);
        Self {
            forward: Direction::new(&net.lstm.forward_dir),
            backward: Direction::new(&net.lstm.backward_dir),
            input,
            hidden,
            attn_dim: attn_b.len(),
            attn_w,
            attn_b,
            attn_v,
            classes: fc_b.len(),
            fc_w,
            fc_b,
        }
    }

    /// Width of a frame's features, as the head takes them.
    pub fn input_dim(&self) -> usize {
        self.input
    }

    /// Logits of one window `[T, input]` (frames in time order).
    ///
    /// # Panics
    /// If `features` is not a whole number of `input`-wide frames, or is empty.
    pub fn classify(&self, features: &[f32]) -> Vec<f32> {
        assert!(
            !features.is_empty() && features.len().is_multiple_of(self.input),
            "clip head: {} values are not frames of {}",
            features.len(),
            self.input
        );
        let t = features.len() / self.input;
        let mut xt = vec![0.0f32; features.len()];
        for (ti, frame) in features.chunks_exact(self.input).enumerate() {
            for (k, &v) in frame.iter().enumerate() {
                xt[k * t + ti] = v;
            }
        }
        let d = 2 * self.hidden;
        let mut hs = vec![0.0f32; t * d]; // [T, 2H]: forward then backward halves
        self.forward.run(&xt, t, false, &mut hs, d, 0);
        self.backward.run(&xt, t, true, &mut hs, d, self.hidden);
        // e_t = v · tanh(W h_t + b); α = softmax(e); context = Σ α_t h_t.
        let e: Vec<f32> = hs
            .chunks_exact(d)
            .map(|h| {
                let mut a = matvec(&self.attn_w, Some(&self.attn_b), h, self.attn_dim);
                a.iter_mut().for_each(|v| *v = v.tanh());
                dot(&self.attn_v, &a)
            })
            .collect();
        let m = e.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let w: Vec<f32> = e.iter().map(|&x| (x - m).exp()).collect();
        let sum: f32 = w.iter().sum();
        let mut context = vec![0.0f32; d];
        for (h, &wt) in hs.chunks_exact(d).zip(&w) {
            context.iter_mut().zip(h).for_each(|(c, &v)| *c += wt / sum * v);
        }
        matvec(&self.fc_w, Some(&self.fc_b), &context, self.classes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GbaConfig;
    use crate::infer::cpu;
    use burn::prelude::*;
    use burn::tensor::TensorData;

    #[test]
    fn matches_burns_classify_for_any_window_length() {
        let config = GbaConfig::new().with_num_classes(7).with_width(0.5).with_hidden(16).with_attn_dim(8);
        let net = Gba::new(&config, &cpu()).expect("config");
        let head = ClipHead::new(&net);
        let p = head.input_dim();
        for t in [1usize, 3, 8] {
            let x: Vec<f32> = (0..t * p).map(|i| ((i * 7919 % 997) as f32 / 498.0 - 1.0) * 2.0).collect();
            let want = values(net.classify(Tensor::<3>::from_data(TensorData::new(x.clone(), [1, t, p]), &cpu())));
            let got = head.classify(&x);
            assert_eq!(got.len(), 7);
            let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(err < 1e-5, "T = {t}: max error {err}");
        }
    }

    #[test]
    #[should_panic(expected = "are not frames of")]
    fn a_window_of_the_wrong_width_is_refused() {
        let net = Gba::new(&GbaConfig::new().with_width(0.5), &cpu()).expect("config");
        ClipHead::new(&net).classify(&[0.0; 10]);
    }
}
