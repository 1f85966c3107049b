//! The inference engine: the folded GBA network on plain `f32` buffers, with no per-op
//! dispatch. burn's Flex backend spends most of a frame in its depthwise kernel and in per-op
//! overhead; this runs the same arithmetic with BatchNorm folded, concatenations written in
//! place, and frames of a batch spread over the threads. Training stays on burn. Speed beside
//! ONNX Runtime, and the per-operation profile: `docs/engine.md`.
//!
//! Files, in a frame's order: this one (the blocks, `frame_features`), [`kernels`] (the
//! convolutions and matrix-vector products), `buffers` (layer buffers recycled per thread),
//! [`pool`] (spinning helpers that split one frame's layers), [`head`] (`classify`: the BiLSTM,
//! temporal attention and classifier).

mod buffers;
pub mod head;
pub mod kernels;
pub mod pool;

use burn::prelude::*;
use burn::tensor::TensorData;
use rayon::prelude::*;

use crate::conv_bn::ConvBn;
use crate::gba::Gba;
use crate::ghost::{GhostBottleneck, GhostModule};
use crate::infer::values;
use head::ClipHead;
use kernels::{Conv, MANY, channel_means, matvec_many, matvec_on};
use pool::SpinPool;
use std::sync::Arc;

impl Conv {
    /// Reads a folded [`ConvBn`].
    fn from_folded(m: &ConvBn) -> Self {
        let [cout, cin_g, k, _] = m.conv.weight.dims();
        let depthwise = m.conv.groups > 1;
        let cin = cin_g * m.conv.groups;
        let bias = m.conv.bias.as_ref().map(|b| values(b.val())).unwrap_or_else(|| vec![0.0; cout]);
        Self {
            cin,
            cout,
            k,
            stride: m.conv.stride[0],
            depthwise,
            relu: m.relu,
            weight: values(m.conv.weight.val()),
            bias,
        }
    }
}

#[derive(Debug, Clone)]
struct Ghost {
    primary: Conv,
    cheap: Conv,
    out_chs: usize,
}

impl Ghost {
    fn new(m: &GhostModule) -> Self {
        Self { primary: Conv::from_folded(&m.primary), cheap: Conv::from_folded(&m.cheap), out_chs: m.out_chs }
    }

    /// `cat(primary(x), cheap(primary(x)))[:out_chs]`, written into one buffer.
    fn run(&self, x: &[f32], h: usize, w: usize, pool: Option<&SpinPool>) -> Vec<f32> {
        let n = h * w;
        let init = self.primary.cout;
        let mut out = buffers::take(2 * init * n);
        let (first, second) = out.split_at_mut(init * n);
        self.primary.run(x, h, w, first, pool);
        self.cheap.run(first, h, w, second, pool);
        out.truncate(self.out_chs * n);
        out
    }
}

#[derive(Debug, Clone)]
struct Se {
    reduce_w: Vec<f32>,
    reduce_b: Vec<f32>,
    expand_w: Vec<f32>,
    expand_b: Vec<f32>,
    rd: usize,
    chs: usize,
}

impl Se {
    /// Scales each channel by `relu6(expand(relu(reduce(mean))) + 3) / 6`, in place.
    fn run(&self, x: &mut [f32], n: usize, pool: Option<&SpinPool>) {
        let pooled = channel_means(x, n);
        let mut r = matvec_on(&self.reduce_w, Some(&self.reduce_b), &pooled, self.rd, pool);
        kernels::relu(&mut r);
        let e = matvec_on(&self.expand_w, Some(&self.expand_b), &r, self.chs, pool);
        Self::scale(x, n, &e);
    }

    /// [`Se::run`] on several frames' maps, each weight read once for all of them.
    fn run_many(&self, xs: &mut [Vec<f32>], n: usize) {
        let pooled: Vec<Vec<f32>> = xs.iter().map(|x| channel_means(x, n)).collect();
        let mut r = matvec_many(&self.reduce_w, Some(&self.reduce_b), &slices(&pooled), self.rd);
        r.iter_mut().for_each(|r| kernels::relu(r));
        let e = matvec_many(&self.expand_w, Some(&self.expand_b), &slices(&r), self.chs);
        for (x, e) in xs.iter_mut().zip(&e) {
            Self::scale(x, n, e);
        }
    }

    /// Each channel times `relu6(e + 3) / 6`.
    fn scale(x: &mut [f32], n: usize, e: &[f32]) {
        for (plane, v) in x.chunks_exact_mut(n).zip(e) {
            let g = (v + 3.0).clamp(0.0, 6.0) / 6.0;
            plane.iter_mut().for_each(|p| *p *= g);
        }
    }
}

/// Borrowed views of owned vectors.
fn slices(v: &[Vec<f32>]) -> Vec<&[f32]> {
    v.iter().map(Vec::as_slice).collect()
}

#[derive(Debug, Clone)]
struct Block {
    ghost1: Ghost,
    conv_dw: Option<Conv>,
    se: Option<Se>,
    ghost2: Ghost,
    shortcut: Option<(Conv, Conv)>,
}

impl Block {
    fn new(b: &GhostBottleneck) -> Self {
        Self {
            ghost1: Ghost::new(&b.ghost1),
            conv_dw: b.conv_dw.as_ref().map(Conv::from_folded),
            se: b.se.as_ref().map(|se| {
                let [rd, chs, _, _] = se.reduce.weight.dims();
                Se {
                    reduce_w: values(se.reduce.weight.val()),
                    reduce_b: se.reduce.bias.as_ref().map(|b| values(b.val())).unwrap_or(vec![0.0; rd]),
                    expand_w: values(se.expand.weight.val()),
                    expand_b: se.expand.bias.as_ref().map(|b| values(b.val())).unwrap_or(vec![0.0; chs]),
                    rd,
                    chs,
                }
            }),
            ghost2: Ghost::new(&b.ghost2),
            shortcut: b.shortcut.as_ref().map(|s| (Conv::from_folded(&s.dw), Conv::from_folded(&s.pw))),
        }
    }

    fn run(&self, x: &[f32], h: usize, w: usize, pool: Option<&SpinPool>) -> (Vec<f32>, usize, usize) {
        let (mut y, hh, ww) = self.front(x, h, w, pool);
        if let Some(se) = &self.se {
            se.run(&mut y, hh * ww, pool);
        }
        (self.back(x, y, h, w, pool), hh, ww)
    }

    /// [`Block::run`] on several frames in step, so that the squeeze-excite weights are read
    /// once for all of them (each frame's result is the same as alone).
    fn run_many(&self, xs: &[Vec<f32>], h: usize, w: usize) -> (Vec<Vec<f32>>, usize, usize) {
        let (mut ys, mut hh, mut ww) = (Vec::with_capacity(xs.len()), h, w);
        for x in xs {
            let y;
            (y, hh, ww) = self.front(x, h, w, None);
            ys.push(y);
        }
        if let Some(se) = &self.se {
            se.run_many(&mut ys, hh * ww);
        }
        (xs.iter().zip(ys).map(|(x, y)| self.back(x, y, h, w, None)).collect(), hh, ww)
    }

    /// The first ghost module and the strided depthwise convolution: `(y, h', w')`.
    fn front(&self, x: &[f32], h: usize, w: usize, pool: Option<&SpinPool>) -> (Vec<f32>, usize, usize) {
        let mut y = self.ghost1.run(x, h, w, pool);
        let (mut hh, mut ww) = (h, w);
        if let Some(dw) = &self.conv_dw {
            let (ho, wo) = (dw.out_size(h), dw.out_size(w));
            let mut z = buffers::take(dw.cout * ho * wo);
            dw.run(&y, h, w, &mut z, pool);
            buffers::give(std::mem::replace(&mut y, z));
            (hh, ww) = (ho, wo);
        }
        (y, hh, ww)
    }

    /// The second ghost module on `y` (after the squeeze-excite), plus the shortcut of `x`.
    fn back(&self, x: &[f32], y: Vec<f32>, h: usize, w: usize, pool: Option<&SpinPool>) -> Vec<f32> {
        let (hh, ww) = self.conv_dw.as_ref().map_or((h, w), |dw| (dw.out_size(h), dw.out_size(w)));
        let mut out = self.ghost2.run(&y, hh, ww, pool);
        buffers::give(y);
        match &self.shortcut {
            None => out.iter_mut().zip(x).for_each(|(o, r)| *o += r),
            Some((dw, pw)) => {
                let (ho, wo) = (dw.out_size(h), dw.out_size(w));
                let mut t = buffers::take(dw.cout * ho * wo);
                dw.run(x, h, w, &mut t, pool);
                let mut r = buffers::take(pw.cout * ho * wo);
                pw.run(&t, ho, wo, &mut r, pool);
                out.iter_mut().zip(&r).for_each(|(o, r)| *o += r);
                buffers::give(t);
                buffers::give(r);
            }
        }
        out
    }
}

/// `frame_features` of a folded [`Gba`], on plain buffers.
#[derive(Debug, Clone)]
pub struct FrameEngine {
    stem: Conv,
    blocks: Vec<Block>,
    head: Conv,
    spatial_w: Vec<f32>,
    spatial_b: f32,
    proj_w: Vec<f32>,
    proj_b: Vec<f32>,
    proj_dim: usize,
    /// Helpers for splitting a single frame's layers; `None` runs on the caller alone.
    pool: Option<Arc<SpinPool>>,
}

impl FrameEngine {
    /// Builds the engine from a network (folding a copy of it if needed).
    pub fn new(net: &Gba) -> Self {
        let folded = if net.backbone.stem.bn.is_some() { net.clone().fold() } else { net.clone() };
        let bb = &folded.backbone;
        let (proj_in, proj_dim) = folded.proj.dims();
        debug_assert_eq!(proj_in, bb.head.conv.weight.dims()[0]);
        Self {
            stem: Conv::from_folded(&bb.stem),
            blocks: bb.stages.iter().flatten().map(Block::new).collect(),
            head: Conv::from_folded(&bb.head),
            spatial_w: values(folded.spatial_attn.conv.weight.val()),
            spatial_b: folded.spatial_attn.conv.bias.as_ref().map(|b| values(b.val())[0]).unwrap_or(0.0),
            proj_w: values(folded.proj.weight.val()),
            proj_b: folded.proj.bias.as_ref().map(|b| values(b.val())).unwrap_or(vec![0.0; proj_dim]),
            proj_dim,
            pool: None,
        }
    }

    /// Lets a single frame use `threads` threads (spinning helpers; see [`pool`]).
    /// Batches of frames instead run one frame per rayon thread.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.pool = (threads > 1).then(|| Arc::new(SpinPool::new(threads - 1)));
        self
    }

    /// Width of a frame's feature vector.
    pub fn feature_dim(&self) -> usize {
        self.proj_dim
    }

    /// The backbone feature map of one `[3, s, s]` frame: `([C, h, w], h, w)`.
    pub fn feature_map(&self, frame: &[f32], s: usize) -> (Vec<f32>, usize, usize) {
        self.feature_map_with(frame, s, self.pool.as_deref())
    }

    fn feature_map_with(&self, frame: &[f32], s: usize, pool: Option<&SpinPool>) -> (Vec<f32>, usize, usize) {
        let (h, w) = (self.stem.out_size(s), self.stem.out_size(s));
        let mut x = buffers::take(self.stem.cout * h * w);
        self.stem.run(frame, s, s, &mut x, pool);
        let (mut hh, mut ww) = (h, w);
        for b in &self.blocks {
            let y;
            (y, hh, ww) = b.run(&x, hh, ww, pool);
            buffers::give(std::mem::replace(&mut x, y));
        }
        let mut f = vec![0.0f32; self.head.cout * hh * ww];
        self.head.run(&x, hh, ww, &mut f, pool);
        buffers::give(x);
        (f, hh, ww)
    }

    /// Features of one `[3, s, s]` frame (ImageNet-normalised, CHW): `[proj_dim]`.
    pub fn frame(&self, frame: &[f32], s: usize) -> Vec<f32> {
        self.frame_with(frame, s, self.pool.as_deref())
    }

    fn frame_with(&self, frame: &[f32], s: usize, pool: Option<&SpinPool>) -> Vec<f32> {
        let (f, h, w) = self.feature_map_with(frame, s, pool);
        let pooled = self.attend(&f, h * w);
        matvec_on(&self.proj_w, Some(&self.proj_b), &pooled, self.proj_dim, pool)
    }

    /// Spatial attention a = sigmoid(w·f + b) per pixel, then the mean over pixels of f·a.
    fn attend(&self, f: &[f32], n: usize) -> Vec<f32> {
        let mut a = vec![self.spatial_b; n];
        for (plane, &wc) in f.chunks_exact(n).zip(&self.spatial_w) {
            a.iter_mut().zip(plane).for_each(|(acc, v)| *acc += wc * v);
        }
        a.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
        f.chunks_exact(n).map(|plane| plane.iter().zip(&a).map(|(v, w)| v * w).sum::<f32>() / n as f32).collect()
    }

    /// Features of a few `[3, s, s]` frames run in step on the calling thread (the views of one
    /// frame, a thread's share of a clip): each block's squeeze-excite and the projection read
    /// their weights once for all of them. The same values as [`FrameEngine::frame`] gives each
    /// frame alone, to the bit.
    pub fn frames_in_step(&self, frames: &[&[f32]], s: usize) -> Vec<Vec<f32>> {
        let (h, w) = (self.stem.out_size(s), self.stem.out_size(s));
        let mut xs: Vec<Vec<f32>> = frames
            .iter()
            .map(|frame| {
                let mut x = buffers::take(self.stem.cout * h * w);
                self.stem.run(frame, s, s, &mut x, None);
                x
            })
            .collect();
        let (mut hh, mut ww) = (h, w);
        for b in &self.blocks {
            let ys;
            (ys, hh, ww) = b.run_many(&xs, hh, ww);
            xs.into_iter().for_each(buffers::give);
            xs = ys;
        }
        let n = hh * ww;
        let mut f = buffers::take(self.head.cout * n);
        let pooled: Vec<Vec<f32>> = xs
            .into_iter()
            .map(|x| {
                self.head.run(&x, hh, ww, &mut f, None);
                buffers::give(x);
                self.attend(&f, n)
            })
            .collect();
        buffers::give(f);
        matvec_many(&self.proj_w, Some(&self.proj_b), &slices(&pooled), self.proj_dim)
    }

    /// Features of `n` frames `[n, 3, s, s]` → `[n · proj_dim]`. Frames run in parallel, in
    /// groups of up to [`MANY`] per thread that run in step; a single frame splits its larger
    /// layers over the threads instead.
    pub fn frames(&self, frames: &[f32], n: usize, s: usize) -> Vec<f32> {
        let per = 3 * s * s;
        if n == 1 {
            return self.frame(&frames[..per], s);
        }
        let group = n.div_ceil(rayon::current_num_threads()).clamp(1, MANY);
        frames[..(n * per).min(frames.len())]
            .par_chunks(group * per)
            .flat_map_iter(|g| self.frames_in_step(&g.chunks_exact(per).collect::<Vec<_>>(), s).into_iter().flatten())
            .collect()
    }

    /// [`Gba::frame_features`] on tensors: `[N, 3, S, S]` → `[N, P]`.
    pub fn frame_features(&self, frames: Tensor<4>) -> Tensor<2> {
        let [n, _, s, _] = frames.dims();
        let device = frames.device();
        let feats = self.frames(&values(frames), n, s);
        Tensor::from_data(TensorData::new(feats, [n, self.proj_dim]), &device)
    }
}

/// A network ready for fast inference: the engine for frames and for the clip head.
#[derive(Debug, Clone)]
pub struct FastGba {
    /// Per-frame path.
    pub engine: FrameEngine,
    /// `classify`: the BiLSTM, temporal attention and classifier.
    pub head: ClipHead,
}

impl FastGba {
    /// Prepares `net` for inference.
    pub fn new(net: &Gba) -> Self {
        Self { engine: FrameEngine::new(net), head: ClipHead::new(net) }
    }

    /// Lets a single frame use `threads` threads.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.engine = self.engine.with_threads(threads);
        self
    }

    /// Logits of clips `[B, T, 3, S, S]`.
    pub fn forward(&self, clip: Tensor<5>) -> Tensor<2> {
        let [b, t, _, s, _] = clip.dims();
        let device = clip.device();
        let feats = self.engine.frames(&values(clip), b * t, s);
        let logits = self.classify(&feats, b);
        let k = logits.len() / b.max(1);
        Tensor::from_data(TensorData::new(logits, [b, k]), &device)
    }

    /// Logits `[B · K]` of `b` windows of frame features `[B, T, P]`.
    pub fn classify(&self, features: &[f32], b: usize) -> Vec<f32> {
        let per = features.len() / b.max(1);
        features.chunks_exact(per.max(1)).take(b).flat_map(|w| self.head.classify(w)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GbaConfig;
    use crate::infer::cpu;

    #[test]
    fn frames_run_in_step_give_each_frame_its_own_features_to_the_bit() {
        let net = Gba::new(&GbaConfig::new().with_width(0.5), &cpu()).expect("config");
        let engine = FrameEngine::new(&net);
        let s = 48;
        for n in [2usize, 5, 9] {
            let frames: Vec<f32> = (0..n * 3 * s * s).map(|i| ((i * 7919) % 255) as f32 / 128.0 - 1.0).collect();
            let batch = engine.frames(&frames, n, s);
            let alone: Vec<f32> = frames.chunks_exact(3 * s * s).flat_map(|f| engine.frame(f, s)).collect();
            assert_eq!(batch, alone, "{n} frames");
        }
    }
}
