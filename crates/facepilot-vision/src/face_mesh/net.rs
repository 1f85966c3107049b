//! The face mesh's forward pass on one 192 × 192 image, in plain `f32` (CHW; the 1 × 1 convs by
//! the GBA engine's gemm kernel, the depthwise and pooling layers shared with BlazeFace's), from
//! the TFLite file's weights. The layout is the graph's own (docs/research/face-mesh.md): a
//! 3 × 3 stride-2 stem, 14 blocks to a 6 × 6 × 128 map, and there two heads: the 468 points
//! (3 more blocks, a 1 × 1 to 32, a block, a 3 × 3 "valid" conv to 1404) and the face flag (a
//! block, a 1 × 1 to 32, a block, a 3 × 3 "valid" conv to one logit). A block is a 3 × 3
//! depthwise conv and a 1 × 1 conv, both with bias, plus the input (max-pooled where the block
//! halves the map, zero-padded to the wider channel count), then a per-channel PReLU.

use std::collections::HashMap;

use crate::blazeface::net::{Pointwise, depthwise, maxpool, sized};
use crate::blazeface::onnx::{Initializer, take};

/// The input side.
pub const INPUT: usize = 192;
/// The points the landmark head gives.
pub const POINTS: usize = 468;

/// Input and output channels, and stride, of blocks 1–17 (`depthwise_conv2d_N`, `conv2d_N+1`,
/// `p_re_lu_N+1`): 1–14 the trunk, 15–17 the landmark head's first three.
const BLOCKS: [(usize, usize, usize); 17] = [
    (16, 16, 1),
    (16, 16, 1),
    (16, 32, 2),
    (32, 32, 1),
    (32, 32, 1),
    (32, 64, 2),
    (64, 64, 1),
    (64, 64, 1),
    (64, 128, 2),
    (128, 128, 1),
    (128, 128, 1),
    (128, 128, 2),
    (128, 128, 1),
    (128, 128, 1),
    (128, 128, 2),
    (128, 128, 1),
    (128, 128, 1),
];

/// Where the trunk ends and the heads part.
const TRUNK: usize = 14;

struct Block {
    cin: usize,
    cout: usize,
    stride: usize,
    /// `[cin, 3, 3]`.
    depthwise: Vec<f32>,
    depthwise_bias: Vec<f32>,
    pointwise: Pointwise,
    /// The PReLU's slopes, `[cout]`.
    alpha: Vec<f32>,
}

/// A 1 × 1 conv to 32 channels and its PReLU, a block, then a 3 × 3 "valid" conv over the whole
/// 3 × 3 map (a dense layer on the map flattened CHW).
struct Tail {
    narrow: Pointwise,
    narrow_alpha: Vec<f32>,
    block: Block,
    out: Pointwise,
}

/// The network's weights.
pub struct Net {
    /// `[16, 3 · 3 · 3]` on im2col'd patches.
    stem: Pointwise,
    stem_alpha: Vec<f32>,
    /// Blocks 1–17.
    blocks: Vec<Block>,
    landmarks: Tail,
    /// The face flag's stride-2 block, before its tail.
    flag_block: Block,
    flag: Tail,
}

/// The raw outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Raw {
    /// `[468 × 3]`: x, y in input pixels, z (depth) on about the same scale.
    pub points: Vec<f32>,
    /// The face flag's logit (face when above 0).
    pub face_logit: f32,
}

/// Buffers kept from one run to the next (as BlazeFace's: fresh large ones cost page faults).
#[derive(Default)]
pub struct Scratch {
    cols: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    dw: Vec<f32>,
    pooled: Vec<f32>,
    padded: Vec<f32>,
    split: Vec<f32>,
}

/// `[o, kh, kw, c]` (TFLite's OHWI) to `[o, c, kh, kw]`, the order of our im2col rows and of a
/// CHW map flattened.
fn ohwi_to_oihw(v: &[f32], o: usize, k: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    for oo in 0..o {
        for ky in 0..k {
            for kx in 0..k {
                for cc in 0..c {
                    out[((oo * c + cc) * k + ky) * k + kx] = v[((oo * k + ky) * k + kx) * c + cc];
                }
            }
        }
    }
    out
}

fn conv(
    w: &HashMap<String, Initializer>,
    index: usize,
    cin: usize,
    cout: usize,
    k: usize,
) -> Result<Pointwise, String> {
    let kernel = take(w, &format!("conv2d_{index}/Kernel"), &[cout, k, k, cin])?;
    Ok(Pointwise {
        cin: cin * k * k,
        cout,
        weight: ohwi_to_oihw(&kernel, cout, k, cin),
        bias: take(w, &format!("conv2d_{index}/Bias"), &[cout])?,
    })
}

fn alpha(w: &HashMap<String, Initializer>, index: usize, c: usize) -> Result<Vec<f32>, String> {
    take(w, &format!("p_re_lu_{index}/Alpha"), &[1, 1, c])
}

/// The block named by its depthwise, 1 × 1 and PReLU layers' numbers.
fn block(
    w: &HashMap<String, Initializer>,
    (dw, pw, prelu): (usize, usize, usize),
    (cin, cout, stride): (usize, usize, usize),
) -> Result<Block, String> {
    let kernel = take(w, &format!("depthwise_conv2d_{dw}/Kernel"), &[1, 3, 3, cin])?;
    Ok(Block {
        cin,
        cout,
        stride,
        depthwise: ohwi_to_oihw(&kernel, 1, 3, cin),
        depthwise_bias: take(w, &format!("depthwise_conv2d_{dw}/Bias"), &[cin])?,
        pointwise: conv(w, pw, cin, cout, 1)?,
        alpha: alpha(w, prelu, cout)?,
    })
}

/// Per-channel PReLU on a CHW map.
fn prelu(x: &mut [f32], alpha: &[f32]) {
    let n = x.len() / alpha.len();
    for (plane, &a) in x.chunks_exact_mut(n).zip(alpha) {
        plane.iter_mut().for_each(|v| *v = if *v < 0.0 { a * *v } else { *v });
    }
}

impl Block {
    /// `x` (`[cin, h, w]`) to `out` (`[cout, h / stride, w / stride]`).
    #[inline(always)]
    fn run(&self, x: &[f32], (h, w): (usize, usize), s: &mut Scratch, out: &mut Vec<f32>) {
        let (ho, wo) = (h / self.stride, w / self.stride);
        let n = ho * wo;
        let dw = sized(&mut s.dw, self.cin * n);
        depthwise(x, self.cin, (h, w), &self.depthwise, self.stride, &mut s.padded, dw);
        for (plane, &b) in dw.chunks_exact_mut(n).zip(&self.depthwise_bias) {
            plane.iter_mut().for_each(|v| *v += b);
        }
        let y = sized(out, self.cout * n);
        self.pointwise.run(dw, n, y);
        // The residual: the input (pooled when the map halves), its channels first.
        let residual = if self.stride == 2 {
            let pooled = sized(&mut s.pooled, self.cin * n);
            maxpool(x, self.cin, h, w, pooled);
            &*pooled
        } else {
            x
        };
        y[..self.cin * n].iter_mut().zip(residual).for_each(|(a, &r)| *a += r);
        prelu(y, &self.alpha);
    }
}

impl Tail {
    /// From a `[128, 3, 3]` map to the head's outputs.
    fn run(&self, x: &[f32], s: &mut Scratch) -> Vec<f32> {
        let mut narrow = vec![0.0; self.narrow.cout * 9];
        self.narrow.run(x, 9, &mut narrow);
        prelu(&mut narrow, &self.narrow_alpha);
        let mut y = Vec::new();
        self.block.run(&narrow, (3, 3), s, &mut y);
        let mut out = vec![0.0; self.out.cout];
        self.out.run(&y, 1, &mut out);
        out
    }
}

impl Net {
    /// Takes the weights from the TFLite file's tensors, checking every shape.
    pub fn from_weights(w: &HashMap<String, Initializer>) -> Result<Self, String> {
        let blocks = BLOCKS
            .iter()
            .enumerate()
            .map(|(i, &shape)| block(w, (i + 1, i + 2, i + 2), shape))
            .collect::<Result<Vec<_>, _>>()?;
        let tail = |narrow: usize, narrow_alpha: usize, names, out: usize, outputs: usize| -> Result<Tail, String> {
            Ok(Tail {
                narrow: conv(w, narrow, 128, 32, 1)?,
                narrow_alpha: alpha(w, narrow_alpha, 32)?,
                block: block(w, names, (32, 32, 1))?,
                out: conv(w, out, 32, outputs, 3)?,
            })
        };
        Ok(Self {
            stem: conv(w, 1, 3, 16, 3)?,
            stem_alpha: alpha(w, 1, 16)?,
            blocks,
            landmarks: tail(19, 19, (18, 20, 20), 21, POINTS * 3)?,
            flag_block: block(w, (23, 28, 26), (128, 128, 2))?,
            flag: tail(29, 27, (24, 30, 28), 31, 1)?,
        })
    }

    /// Runs on `input` (`192 × 192 × 3`, HWC, RGB in [0, 1]).
    pub fn run(&self, input: &[f32], scratch: &mut Scratch) -> Raw {
        assert_eq!(input.len(), INPUT * INPUT * 3, "the face mesh's input is 192 × 192 × 3");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { self.run_avx2(input, scratch) };
        }
        self.run_body(input, scratch)
    }

    /// The same, compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(&self, input: &[f32], scratch: &mut Scratch) -> Raw {
        self.run_body(input, scratch)
    }

    #[inline(always)]
    fn run_body(&self, input: &[f32], s: &mut Scratch) -> Raw {
        // Stem: im2col of the 3 × 3 stride-2 patches; "same" padding puts the one extra row and
        // column at the bottom and right.
        let (mut h, mut w) = (INPUT / 2, INPUT / 2);
        let cols = sized(&mut s.cols, 27 * h * w);
        for c in 0..3 {
            for ky in 0..3 {
                for kx in 0..3 {
                    let plane = &mut cols[((c * 3 + ky) * 3 + kx) * h * w..][..h * w];
                    for oy in 0..h {
                        let iy = oy * 2 + ky;
                        for ox in 0..w {
                            let ix = ox * 2 + kx;
                            plane[oy * w + ox] =
                                if iy < INPUT && ix < INPUT { input[(iy * INPUT + ix) * 3 + c] } else { 0.0 };
                        }
                    }
                }
            }
        }
        let mut x = std::mem::take(&mut s.x);
        let mut y = std::mem::take(&mut s.y);
        self.stem.run(cols, h * w, sized(&mut x, 16 * h * w));
        prelu(&mut x, &self.stem_alpha);
        let mut split = std::mem::take(&mut s.split);
        for (i, b) in self.blocks.iter().enumerate() {
            if i == TRUNK {
                split.clone_from(&x); // the 6 × 6 map both heads start from
            }
            b.run(&x, (h, w), s, &mut y);
            std::mem::swap(&mut x, &mut y);
            (h, w) = (h / b.stride, w / b.stride);
        }
        let points = self.landmarks.run(&x, s);
        self.flag_block.run(&split, (6, 6), s, &mut y);
        let face_logit = self.flag.run(&y, s)[0];
        (s.x, s.y, s.split) = (x, y, split);
        Raw { points, face_logit }
    }
}
