//! BlazeFace's forward pass on one 128 × 128 image, in plain `f32` (CHW; the 1 × 1 convs by
//! the GBA engine's gemm kernel, the rest by hand), from the ONNX file's weights. The layout is the graph's own: a
//! 5 × 5 stride-2 stem, 16 BlazeBlocks (3 × 3 depthwise, 1 × 1 conv, a residual that is
//! max-pooled where the block halves the map and zero-padded to the wider channel count, ReLU),
//! and four 1 × 1 heads: scores and regressors on the 16 × 16 map after block 10, and on the
//! 8 × 8 map after block 15. TensorFlow's "same" padding puts a stride-2 layer's extra row and
//! column at the bottom and right, as the ONNX `pads` say.

use std::collections::HashMap;

use facepilot_model::engine::kernels::relu;

use super::onnx::Initializer;

const PREFIX: &str = "StatefulPartitionedCall/functional_1/";

/// Input and output channels, and stride, of the 16 blocks.
const BLOCKS: [(usize, usize, usize); 16] = [
    (24, 24, 1),
    (24, 28, 1),
    (28, 32, 2),
    (32, 36, 1),
    (36, 42, 1),
    (42, 48, 2),
    (48, 56, 1),
    (56, 64, 1),
    (64, 72, 1),
    (72, 80, 1),
    (80, 88, 1),
    (88, 96, 2),
    (96, 96, 1),
    (96, 96, 1),
    (96, 96, 1),
    (96, 96, 1),
];

/// A 1 × 1 convolution (or an im2col'd larger one): `weight` is `[cout, cin]`.
pub(crate) struct Pointwise {
    pub(crate) cin: usize,
    pub(crate) cout: usize,
    pub(crate) weight: Vec<f32>,
    pub(crate) bias: Vec<f32>,
}

impl Pointwise {
    /// `out[cout, n] = W · x[cin, n] + b`.
    pub(crate) fn run(&self, x: &[f32], n: usize, out: &mut [f32]) {
        debug_assert_eq!(self.weight.len(), self.cout * self.cin);
        facepilot_model::engine::kernels::pointwise(x, n, self.cin, &self.weight, &self.bias, false, out);
    }
}

struct Block {
    cin: usize,
    cout: usize,
    stride: usize,
    /// `[cin, 3, 3]`, no bias.
    depthwise: Vec<f32>,
    pointwise: Pointwise,
}

/// The network's weights.
pub struct Net {
    /// `[24, 3 · 5 · 5]`.
    stem: Pointwise,
    blocks: Vec<Block>,
    /// Scores and regressors on the 16 × 16 map (2 anchors a cell), then on the 8 × 8 (6).
    heads: [Pointwise; 4],
}

/// Buffers kept from one run to the next: fresh ones each frame would cost a page fault per
/// 4 KiB (large allocations come straight from the kernel), more than the layers themselves.
#[derive(Default)]
pub struct Scratch {
    cols: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    dw: Vec<f32>,
    pooled: Vec<f32>,
    padded: Vec<f32>,
    mid: Vec<f32>,
    head: Vec<f32>,
}

/// `v` resized to `n` (contents unspecified: every user overwrites it).
pub(crate) fn sized(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    v.resize(n, 0.0);
    &mut v[..n]
}

/// The raw outputs: a score logit and 16 regressors for each of the 896 anchors.
pub struct Raw {
    /// `[896]`.
    pub scores: Vec<f32>,
    /// `[896, 16]`.
    pub regressors: Vec<f32>,
}

fn take(w: &HashMap<String, Initializer>, name: &str, dims: &[usize]) -> Result<Vec<f32>, String> {
    super::onnx::take(w, &format!("{PREFIX}{name}"), dims)
}

fn conv(
    w: &HashMap<String, Initializer>,
    index: usize,
    cin: usize,
    cout: usize,
    k: usize,
) -> Result<Pointwise, String> {
    let name = if index == 0 { "conv2d".to_string() } else { format!("conv2d_{index}") };
    Ok(Pointwise {
        cin: cin * k * k,
        cout,
        weight: take(w, &format!("{name}/Conv2D/ReadVariableOp:0"), &[cout, cin, k, k])?,
        bias: take(w, &format!("{name}/BiasAdd/ReadVariableOp:0"), &[cout])?,
    })
}

/// 3 × 3 depthwise, no bias: stride 1 with a one-pixel border, or stride 2 with the extra row
/// and column at the bottom and right.
#[inline(always)]
pub(crate) fn depthwise(
    x: &[f32],
    c: usize,
    (h, w): (usize, usize),
    weight: &[f32],
    stride: usize,
    padded: &mut Vec<f32>,
    out: &mut [f32],
) {
    let (ho, wo) = (h / stride, w / stride);
    let (ph, pw) = (h + 2, w + 2);
    padded.clear();
    padded.resize(ph * pw, 0.0);
    for ch in 0..c {
        let src = &x[ch * h * w..][..h * w];
        // Zero border all round; stride 2 reads it from (1, 1), i.e. no top/left padding.
        for y in 0..h {
            padded[(y + 1) * pw + 1..][..w].copy_from_slice(&src[y * w..][..w]);
        }
        let k = &weight[ch * 9..][..9];
        let o = &mut out[ch * ho * wo..][..ho * wo];
        let off = if stride == 1 { 0 } else { 1 };
        for oy in 0..ho {
            let row = &mut o[oy * wo..][..wo];
            row.fill(0.0);
            for ky in 0..3 {
                let py = oy * stride + ky + off;
                let line = &padded[py * pw..][..pw];
                for kx in 0..3 {
                    let kw = k[ky * 3 + kx];
                    if stride == 1 {
                        for (r, &v) in row.iter_mut().zip(&line[kx..kx + wo]) {
                            *r += kw * v;
                        }
                    } else {
                        for (ox, r) in row.iter_mut().enumerate() {
                            *r += kw * line[ox * 2 + kx + off];
                        }
                    }
                }
            }
        }
    }
}

/// 2 × 2 max-pool, stride 2.
#[inline(always)]
pub(crate) fn maxpool(x: &[f32], c: usize, h: usize, w: usize, out: &mut [f32]) {
    let (ho, wo) = (h / 2, w / 2);
    for ch in 0..c {
        let src = &x[ch * h * w..][..h * w];
        for oy in 0..ho {
            for ox in 0..wo {
                let (a, b) = (src[2 * oy * w + 2 * ox], src[2 * oy * w + 2 * ox + 1]);
                let (c2, d) = (src[(2 * oy + 1) * w + 2 * ox], src[(2 * oy + 1) * w + 2 * ox + 1]);
                out[ch * ho * wo + oy * wo + ox] = a.max(b).max(c2.max(d));
            }
        }
    }
}

impl Net {
    /// Takes the weights from an ONNX file's initializers, checking every shape.
    pub fn from_initializers(w: &HashMap<String, Initializer>) -> Result<Self, String> {
        let mut blocks = Vec::new();
        for (i, &(cin, cout, stride)) in BLOCKS.iter().enumerate() {
            let dw = if i == 0 { "depthwise_conv2d".to_string() } else { format!("depthwise_conv2d_{i}") };
            blocks.push(Block {
                cin,
                cout,
                stride,
                depthwise: take(w, &format!("{dw}/depthwise/ReadVariableOp:0"), &[cin, 1, 3, 3])?,
                pointwise: conv(w, i + 1, cin, cout, 1)?,
            });
        }
        Ok(Self {
            stem: conv(w, 0, 3, 24, 5)?,
            blocks,
            heads: [conv(w, 17, 88, 2, 1)?, conv(w, 19, 88, 32, 1)?, conv(w, 18, 96, 6, 1)?, conv(w, 20, 96, 96, 1)?],
        })
    }

    /// Runs on `input` (`128 × 128 × 3`, HWC, RGB in [-1, 1]).
    pub fn run(&self, input: &[f32], scratch: &mut Scratch) -> Raw {
        assert_eq!(input.len(), super::INPUT * super::INPUT * 3, "BlazeFace's input is 128 × 128 × 3");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.run_avx2(input, scratch) };
        }
        self.run_body(input, scratch)
    }

    /// The same, compiled for AVX2 + FMA (the loops below vectorise twice as wide).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(&self, input: &[f32], scratch: &mut Scratch) -> Raw {
        self.run_body(input, scratch)
    }

    #[inline(always)]
    fn run_body(&self, input: &[f32], s: &mut Scratch) -> Raw {
        const S: usize = super::INPUT;
        // Stem: im2col of the 5 × 5 stride-2 patches, padding 1 top/left and 2 bottom/right.
        let (mut h, mut w) = (S / 2, S / 2);
        let cols = sized(&mut s.cols, 75 * h * w);
        cols.fill(0.0);
        for c in 0..3 {
            for ky in 0..5 {
                for kx in 0..5 {
                    let plane = &mut cols[((c * 5 + ky) * 5 + kx) * h * w..][..h * w];
                    for oy in 0..h {
                        let iy = (oy * 2 + ky) as isize - 1;
                        if !(0..S as isize).contains(&iy) {
                            continue;
                        }
                        for ox in 0..w {
                            let ix = (ox * 2 + kx) as isize - 1;
                            if (0..S as isize).contains(&ix) {
                                plane[oy * w + ox] = input[(iy as usize * S + ix as usize) * 3 + c];
                            }
                        }
                    }
                }
            }
        }
        self.stem.run(cols, h * w, sized(&mut s.x, 24 * h * w));
        relu(&mut s.x);
        for (i, b) in self.blocks.iter().enumerate() {
            let (ho, wo) = (h / b.stride, w / b.stride);
            let dw = sized(&mut s.dw, b.cin * ho * wo);
            depthwise(&s.x, b.cin, (h, w), &b.depthwise, b.stride, &mut s.padded, dw);
            let y = sized(&mut s.y, b.cout * ho * wo);
            b.pointwise.run(dw, ho * wo, y);
            // The residual: the input (pooled when the map halves), zero-padded to cout.
            let n = b.cin * ho * wo;
            if b.stride == 2 {
                let pooled = sized(&mut s.pooled, n);
                maxpool(&s.x, b.cin, h, w, pooled);
                y[..n].iter_mut().zip(pooled.iter()).for_each(|(a, &r)| *a += r);
            } else {
                y[..n].iter_mut().zip(&s.x).for_each(|(a, &r)| *a += r);
            }
            relu(y);
            std::mem::swap(&mut s.x, &mut s.y);
            s.x.truncate(b.cout * ho * wo);
            (h, w) = (ho, wo);
            if i == 10 {
                s.mid.clone_from(&s.x);
            }
        }
        // Heads, from CHW to (cell, anchor)-major rows, as the ONNX's Transpose + Reshape.
        let mut scores = Vec::with_capacity(896);
        let mut regressors = Vec::with_capacity(896 * 16);
        for (map, side, score_head, reg_head) in
            [(&s.mid, 16, &self.heads[0], &self.heads[1]), (&s.x, 8, &self.heads[2], &self.heads[3])]
        {
            let n = side * side;
            let per_cell = score_head.cout;
            let heads = sized(&mut s.head, (per_cell + reg_head.cout) * n);
            let (sc, r) = heads.split_at_mut(per_cell * n);
            score_head.run(map, n, sc);
            reg_head.run(map, n, r);
            for cell in 0..n {
                for a in 0..per_cell {
                    scores.push(sc[a * n + cell]);
                    for j in 0..16 {
                        regressors.push(r[(a * 16 + j) * n + cell]);
                    }
                }
            }
        }
        Raw { scores, regressors }
    }
}
