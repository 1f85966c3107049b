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
use kernels::{Conv, channel_means, matvec_on};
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
        for (plane, v) in x.chunks_exact_mut(n).zip(e) {
            let g = (v + 3.0).clamp(0.0, 6.0) / 6.0;
            plane.iter_mut().for_each(|p| *p *= g);
        }
    }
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
        let mut y = self.ghost1.run(x, h, w, pool);
        let (mut hh, mut ww) = (h, w);
        if let Some(dw) = &self.conv_dw {
            let (ho, wo) = (dw.out_size(h), dw.out_size(w));
            let mut z = buffers::take(dw.cout * ho * wo);
            dw.run(&y, h, w, &mut z, pool);
            buffers::give(std::mem::replace(&mut y, z));
            (hh, ww) = (ho, wo);
        }
        if let Some(se) = &self.se {
            se.run(&mut y, hh * ww, pool);
        }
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
        (out, hh, ww)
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
        let n = h * w;
        // Spatial attention a = sigmoid(w·f + b) per pixel, then mean over pixels of f·a.
        let mut a = vec![self.spatial_b; n];
        for (plane, &wc) in f.chunks_exact(n).zip(&self.spatial_w) {
            a.iter_mut().zip(plane).for_each(|(acc, v)| *acc += wc * v);
        }
        a.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
        let pooled: Vec<f32> =
            f.chunks_exact(n).map(|plane| plane.iter().zip(&a).map(|(v, w)| v * w).sum::<f32>() / n as f32).collect();
        matvec_on(&self.proj_w, Some(&self.proj_b), &pooled, self.proj_dim, pool)
    }

    /// Features of `n` frames `[n, 3, s, s]` → `[n · proj_dim]`; frames run in parallel,
    /// a single frame splits its larger layers over the threads instead.
    pub fn frames(&self, frames: &[f32], n: usize, s: usize) -> Vec<f32> {
        let per = 3 * s * s;
        if n == 1 {
            return self.frame(&frames[..per], s);
        }
        frames.par_chunks_exact(per).take(n).flat_map_iter(|f| self.frame_with(f, s, None)).collect()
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
