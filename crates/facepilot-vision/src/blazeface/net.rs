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
    if stride == 2 {
        return depthwise_stride2(x, c, (h, w), weight, padded, out);
    }
    // Each channel is copied into a zero-bordered plane of pitch w + 2 and the output computed
    // over that plane flattened, two border columns a row included: one long run of 8-wide
    // chunks, each read by the 9 taps and stored once, whatever the map's width (the small maps'
    // rows are 3–12 wide, too short for a loop per row). The valid columns are copied out after.
    let pw = w + 2;
    let n = h * pw;
    // The plane, 2 more (the last row's border columns read 2 past it), then the flat output.
    let plane_len = (h + 2) * pw + 2;
    padded.clear();
    padded.resize(plane_len + n, 0.0);
    let (plane, flat) = padded.split_at_mut(plane_len);
    for ch in 0..c {
        let src = &x[ch * h * w..][..h * w];
        for y in 0..h {
            plane[(y + 1) * pw + 1..][..w].copy_from_slice(&src[y * w..][..w]);
        }
        let k: [f32; 9] = weight[ch * 9..][..9].try_into().expect("9 taps");
        let offsets: [usize; 9] = std::array::from_fn(|t| (t / 3) * pw + t % 3);
        let chunks = n / 8;
        for i in 0..chunks {
            let p = i * 8;
            let mut acc = [0f32; 8];
            for t in 0..9 {
                let src: &[f32; 8] = plane[p + offsets[t]..][..8].try_into().expect("8 values");
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a += k[t] * v;
                }
            }
            flat[p..p + 8].copy_from_slice(&acc);
        }
        for p in chunks * 8..n {
            flat[p] = (0..9).map(|t| k[t] * plane[p + offsets[t]]).sum();
        }
        let o = &mut out[ch * h * w..][..h * w];
        for y in 0..h {
            o[y * w..][..w].copy_from_slice(&flat[y * pw..][..w]);
        }
    }
}

/// The stride-2 case (an even map): output (oy, ox) reads input rows and columns 2·o … 2·o + 2,
/// the last one past the edge reading zero. Each input row is split into its even and odd
/// columns once, so the three taps of a row read contiguous runs (they vectorise) instead of
/// gathering every other value.
#[inline(always)]
fn depthwise_stride2(
    x: &[f32],
    c: usize,
    (h, w): (usize, usize),
    weight: &[f32],
    split: &mut Vec<f32>,
    out: &mut [f32],
) {
    debug_assert!(h % 2 == 0 && w % 2 == 0, "stride-2 depthwise on an odd map");
    let (ho, wo) = (h / 2, w / 2);
    // Per input row, and one zero row below the map: `even[0..wo]`, then `odd[0..wo]`.
    let rw = 2 * wo;
    split.clear();
    split.resize((h + 1) * rw, 0.0);
    for ch in 0..c {
        let src = &x[ch * h * w..][..h * w];
        for y in 0..h {
            let (even, odd) = split[y * rw..][..rw].split_at_mut(wo);
            for (j, pair) in src[y * w..][..2 * wo].chunks_exact(2).enumerate() {
                even[j] = pair[0];
                odd[j] = pair[1];
            }
        }
        let k = &weight[ch * 9..][..9];
        let o = &mut out[ch * ho * wo..][..ho * wo];
        for oy in 0..ho {
            let row = &mut o[oy * wo..][..wo];
            row.fill(0.0);
            for ky in 0..3 {
                let line = &split[(2 * oy + ky) * rw..][..rw];
                let (even, odd) = line.split_at(wo);
                let (k0, k1, k2) = (k[ky * 3], k[ky * 3 + 1], k[ky * 3 + 2]);
                // Columns 2·ox, 2·ox + 1, 2·ox + 2: even[ox], odd[ox], even[ox + 1] (past the
                // right edge, zero, for the last ox).
                for (ox, r) in row.iter_mut().enumerate() {
                    *r += k0 * even[ox] + k1 * odd[ox];
                }
                for (r, &v) in row[..wo - 1].iter_mut().zip(&even[1..]) {
                    *r += k2 * v;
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
