//! Plain-`f32` kernels for one frame in CHW layout: the folded backbone's only operations.
//!
//! Each kernel writes into a caller-provided slice, so a ghost module's two halves land in one
//! buffer (the concatenation costs nothing) and nothing allocates per layer beyond its output.

use std::sync::Mutex;

use gemm::Parallelism;

use super::pool::SpinPool;

/// Below this many multiply-adds a kernel runs on one thread: splitting costs more than it saves.
const PARALLEL_MACS: usize = 1 << 18;

/// A convolution with BatchNorm folded in: `weight` is `[cout, cin/groups · k · k]`.
#[derive(Debug, Clone)]
pub struct Conv {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Square kernel.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// One filter per channel (`groups == cin`, `cout == cin`).
    pub depthwise: bool,
    /// ReLU after the bias.
    pub relu: bool,
    /// Folded weights.
    pub weight: Vec<f32>,
    /// Folded bias, `[cout]`.
    pub bias: Vec<f32>,
}

impl Conv {
    /// Output side for an input side (padding k/2).
    pub fn out_size(&self, h: usize) -> usize {
        (h + 2 * (self.k / 2) - self.k) / self.stride + 1
    }

    /// Runs on `x` (`[cin, h, w]`) into `out` (`[cout, ho, wo]`). With a pool, a layer big
    /// enough splits its output channels into one block per thread: one hand-off per layer,
    /// each block a single-threaded kernel.
    pub fn run(&self, x: &[f32], h: usize, w: usize, out: &mut [f32], pool: Option<&SpinPool>) {
        let (ho, wo) = (self.out_size(h), self.out_size(w));
        debug_assert_eq!(x.len(), self.cin * h * w);
        debug_assert_eq!(out.len(), self.cout * ho * wo);
        let per_out = if self.depthwise { self.k * self.k } else { self.cin * self.k * self.k };
        let cols;
        let src = if !self.depthwise && (self.k > 1 || self.stride > 1) {
            cols = im2col(x, self.cin, h, w, self.k, self.stride);
            &cols[..]
        } else {
            x
        };
        let plane = ho * wo;
        match pool {
            Some(pool) if self.cout * per_out * plane >= PARALLEL_MACS => {
                let per_block = self.cout.div_ceil(pool.width());
                let blocks: Vec<Mutex<&mut [f32]>> = out.chunks_mut(per_block * plane).map(Mutex::new).collect();
                pool.run(&|i| {
                    if let Some(block) = blocks.get(i) {
                        let mut o = block.lock().unwrap_or_else(|e| e.into_inner());
                        let c0 = i * per_block;
                        let c1 = c0 + o.len() / plane;
                        self.run_channels(src, h, w, c0, c1, &mut o);
                    }
                });
            }
            _ => self.run_channels(src, h, w, 0, self.cout, out),
        }
    }

    /// Output channels `c0..c1` into `out`; `src` is `x`, or its im2col for dense k×k convs.
    fn run_channels(&self, src: &[f32], h: usize, w: usize, c0: usize, c1: usize, out: &mut [f32]) {
        let (ho, wo) = (self.out_size(h), self.out_size(w));
        let bias = &self.bias[c0..c1];
        if self.depthwise {
            let kk = self.k * self.k;
            let mut scratch = Vec::new();
            for (i, o) in out.chunks_exact_mut(ho * wo).enumerate() {
                let ch = c0 + i;
                let plane = &src[ch * h * w..(ch + 1) * h * w];
                depthwise_plane(plane, h, w, &self.weight[ch * kk..(ch + 1) * kk], bias[i], self, o, &mut scratch);
            }
        } else {
            let cin = self.cin * self.k * self.k;
            pointwise(src, ho * wo, cin, &self.weight[c0 * cin..c1 * cin], bias, self.relu, out);
        }
    }
}

/// `out[cout, n] = W[cout, cin] · x[cin, n] + b` (then ReLU), by gemm on one thread.
pub fn pointwise(x: &[f32], n: usize, cin: usize, weight: &[f32], bias: &[f32], relu_after: bool, out: &mut [f32]) {
    let cout = bias.len();
    assert!(weight.len() == cout * cin && x.len() == cin * n && out.len() == cout * n, "pointwise: shapes");
    for (row, &b) in out.chunks_exact_mut(n).zip(bias) {
        row.fill(b);
    }
    // SAFETY: the three matrices are dense row-major slices of exactly the sizes given
    // (checked above and in `Conv::run`).
    unsafe {
        gemm::gemm(
            cout,
            n,
            cin,
            out.as_mut_ptr(),
            1,
            n as isize,
            true,
            weight.as_ptr(),
            1,
            cin as isize,
            x.as_ptr(),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
    if relu_after {
        relu(out);
    }
}

/// `[cin·k·k, ho·wo]` patches of a padded (k/2) input, for dense k×k convs (the stem).
fn im2col(x: &[f32], cin: usize, h: usize, w: usize, k: usize, s: usize) -> Vec<f32> {
    let p = (k / 2) as isize;
    let ho = (h + 2 * (k / 2) - k) / s + 1;
    let wo = (w + 2 * (k / 2) - k) / s + 1;
    let mut cols = vec![0.0f32; cin * k * k * ho * wo];
    for ci in 0..cin {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for ky in 0..k {
            for kx in 0..k {
                let row = ((ci * k + ky) * k + kx) * ho * wo;
                for oy in 0..ho {
                    let iy = (oy * s) as isize + ky as isize - p;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    let dst = &mut cols[row + oy * wo..row + (oy + 1) * wo];
                    for (ox, d) in dst.iter_mut().enumerate() {
                        let ix = (ox * s) as isize + kx as isize - p;
                        if ix >= 0 && ix < w as isize {
                            *d = src[ix as usize];
                        }
                    }
                }
            }
        }
    }
    cols
}

/// One depthwise channel: dispatches to copies of the kernel specialised (by constant
/// propagation) for the common (k, stride) pairs, compiled for AVX2/FMA where the CPU has them.
#[allow(clippy::too_many_arguments)]
fn depthwise_plane(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: f32,
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function is compiled for.
        unsafe { depthwise_plane_avx2(x, h, w, wt, bias, c, out, scratch) };
        return;
    }
    depthwise_plane_any(x, h, w, wt, bias, c, out, scratch);
}

macro_rules! specialised {
    ($x:ident, $h:ident, $w:ident, $wt:ident, $bias:ident, $c:ident, $out:ident, $scratch:ident) => {
        match ($c.k, $c.stride) {
            (3, 1) => depthwise_plane_body(3, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (3, 2) => depthwise_plane_body(3, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (5, 1) => depthwise_plane_body(5, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (5, 2) => depthwise_plane_body(5, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (1, 1) => depthwise_plane_body(1, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (7, 1) => depthwise_plane_body(7, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (7, 2) => depthwise_plane_body(7, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (k, s) => depthwise_plane_body(k, s, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn depthwise_plane_avx2(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: f32,
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    specialised!(x, h, w, wt, bias, c, out, scratch)
}

#[allow(clippy::too_many_arguments)]
fn depthwise_plane_any(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: f32,
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    specialised!(x, h, w, wt, bias, c, out, scratch)
}

/// One channel. The input is laid out zero-padded and split into `stride × stride` phases
/// (phase (qy, qx) holds padded pixels (qy + i·s, qx + j·s)), all `wq` wide. Output pixel
/// (oy, ox) of tap (ky, kx) then reads phase (ky mod s, kx mod s) at (oy + ky/s, ox + kx/s),
/// so each tap is one contiguous multiply-add over the whole plane computed `wq` wide; the
/// columns past `wo` are scratch and dropped at the end. No bounds logic in the inner loop.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn depthwise_plane_body(
    k: usize,
    s: usize,
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: f32,
    relu_after: bool,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    let p = k / 2;
    let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let (hq, wq) = ((h + 2 * p).div_ceil(s), (w + 2 * p).div_ceil(s));
    let phase_len = (hq + 1) * wq; // one spare row: the last taps run a few columns over
    let ext = ho * wq;
    // Every phase element is written once (input value or padding zero): no separate memset.
    scratch.resize(s * s * phase_len + ext, 0.0);
    let (phases, acc) = scratch.split_at_mut(s * s * phase_len);
    for qy in 0..s {
        for i in 0..hq + 1 {
            let py = qy + i * s; // padded row
            let input_row = py.checked_sub(p).filter(|&y| y < h);
            for qx in 0..s {
                let dst = &mut phases[(qy * s + qx) * phase_len + i * wq..][..wq];
                let Some(y) = input_row else {
                    dst.fill(0.0);
                    continue;
                };
                let row = &x[y * w..(y + 1) * w];
                // Padded column qx + j·s is input column qx + j·s − p.
                let j0 = p.saturating_sub(qx).div_ceil(s).min(wq);
                dst[..j0].fill(0.0);
                let x0 = qx + j0 * s - p;
                let mut j = j0;
                if x0 < w {
                    if s == 1 {
                        let n = (w - x0).min(wq - j0);
                        dst[j0..j0 + n].copy_from_slice(&row[x0..x0 + n]);
                        j += n;
                    } else {
                        for (d, &v) in dst[j0..].iter_mut().zip(row[x0..].iter().step_by(s)) {
                            *d = v;
                            j += 1;
                        }
                    }
                }
                dst[j..].fill(0.0);
            }
        }
    }
    acc.fill(bias);
    for ky in 0..k {
        for kx in 0..k {
            let start = ((ky % s) * s + kx % s) * phase_len + (ky / s) * wq + kx / s;
            axpy_body(acc, wt[ky * k + kx], &phases[start..start + ext]);
        }
    }
    for (orow, arow) in out.chunks_exact_mut(wo).zip(acc.chunks_exact(wq)) {
        orow.copy_from_slice(&arow[..wo]);
        if relu_after {
            for v in orow.iter_mut() {
                *v = v.max(0.0);
            }
        }
    }
}

/// `y += a·x`, with AVX2/FMA where the CPU has them.
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function is compiled for.
        unsafe { axpy_avx2(y, a, x) };
        return;
    }
    axpy_body(y, a, x);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn axpy_avx2(y: &mut [f32], a: f32, x: &[f32]) {
    axpy_body(y, a, x);
}

#[inline(always)]
fn axpy_body(y: &mut [f32], a: f32, x: &[f32]) {
    for (o, &i) in y.iter_mut().zip(x) {
        *o += a * i;
    }
}

/// In-place ReLU.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// `y = W x + b` for one vector; `W` is `[out, in]`.
pub fn matvec(w: &[f32], b: Option<&[f32]>, x: &[f32], out: usize) -> Vec<f32> {
    let n = x.len();
    (0..out).map(|o| dot(&w[o * n..(o + 1) * n], x) + b.map_or(0.0, |b| b[o])).collect()
}

/// Dot product with AVX2/FMA where the CPU has them.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function is compiled for.
        return unsafe { dot_avx2(a, b) };
    }
    dot_body(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn dot_avx2(a: &[f32], b: &[f32]) -> f32 {
    dot_body(a, b)
}

/// Sixteen independent accumulators, so it vectorises and is not bound by the latency of
/// one long chain of additions.
#[inline(always)]
fn dot_body(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] = x[i].mul_add(y[i], acc[i]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Mean of each `n`-long channel.
pub fn channel_means(x: &[f32], n: usize) -> Vec<f32> {
    x.chunks_exact(n).map(|c| c.iter().sum::<f32>() / n as f32).collect()
}
