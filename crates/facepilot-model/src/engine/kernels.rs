//! Plain-`f32` kernels for one frame in CHW layout: the folded backbone's only operations.
//!
//! Each kernel writes into a caller-provided slice, so a ghost module's two halves land in one
//! buffer (the concatenation costs nothing) and nothing allocates per layer beyond its output.

use std::sync::Mutex;

use gemm::Parallelism;

use super::pool::SpinPool;

/// Below this many multiply-adds a kernel runs on one thread: splitting costs more than it saves.
const PARALLEL_MACS: usize = 1 << 18;

/// How many gemm multiply-adds a depthwise one is worth, for [`PARALLEL_MACS`].
const DEPTHWISE_WEIGHT: usize = 8;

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
        // A depthwise layer costs more per multiply-add than a gemm (its padded copy, short
        // rows): weigh its MACs up so that mid-sized ones split too.
        let per_out = if self.depthwise { DEPTHWISE_WEIGHT * self.k * self.k } else { self.cin * self.k * self.k };
        let cols = (!self.depthwise && (self.k > 1 || self.stride > 1))
            .then(|| im2col(x, self.cin, h, w, self.k, self.stride));
        let src = cols.as_deref().unwrap_or(x);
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
        if let Some(cols) = cols {
            super::buffers::give(cols);
        }
    }

    /// Output channels `c0..c1` into `out`; `src` is `x`, or its im2col for dense k×k convs.
    fn run_channels(&self, src: &[f32], h: usize, w: usize, c0: usize, c1: usize, out: &mut [f32]) {
        let (ho, wo) = (self.out_size(h), self.out_size(w));
        let bias = &self.bias[c0..c1];
        if self.depthwise {
            let kk = self.k * self.k;
            let mut scratch = super::buffers::take(phases_len(self.k, self.stride, h, w));
            let planes = &src[c0 * h * w..c1 * h * w];
            depthwise_planes(planes, h, w, &self.weight[c0 * kk..c1 * kk], bias, self, out, &mut scratch);
            super::buffers::give(scratch);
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

/// `[cin·k·k, ho·wo]` patches of a padded (k/2) input, for dense k×k convs (the stem). Every
/// value is written (input or padding zero), so the buffer comes unzeroed from the recycler.
fn im2col(x: &[f32], cin: usize, h: usize, w: usize, k: usize, s: usize) -> Vec<f32> {
    let p = k / 2;
    let ho = (h + 2 * p - k) / s + 1;
    let wo = (w + 2 * p - k) / s + 1;
    let mut cols = super::buffers::take(cin * k * k * ho * wo);
    for ci in 0..cin {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for ky in 0..k {
            for kx in 0..k {
                let row = ((ci * k + ky) * k + kx) * ho * wo;
                // Output columns whose input column ox·s + kx − p lies inside the row.
                let lo = p.saturating_sub(kx).div_ceil(s).min(wo);
                let hi = ((w + p).saturating_sub(kx)).div_ceil(s).clamp(lo, wo);
                for (oy, dst) in cols[row..row + ho * wo].chunks_exact_mut(wo).enumerate() {
                    let Some(iy) = (oy * s + ky).checked_sub(p).filter(|&y| y < h) else {
                        dst.fill(0.0);
                        continue;
                    };
                    let src = &plane[iy * w..(iy + 1) * w];
                    dst[..lo].fill(0.0);
                    dst[hi..].fill(0.0);
                    let x0 = lo * s + kx - p;
                    for (d, &v) in dst[lo..hi].iter_mut().zip(src[x0..].iter().step_by(s)) {
                        *d = v;
                    }
                }
            }
        }
    }
    cols
}

/// Depthwise channels (`x` holds their input planes, `out` their outputs): dispatches once per
/// layer to copies of the kernel specialised (by constant propagation) for the common
/// (k, stride) pairs, compiled for AVX2/FMA where the CPU has them. (Dispatching per plane cost
/// as much as the late layers' 4×4 planes themselves.)
#[allow(clippy::too_many_arguments)]
fn depthwise_planes(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: &[f32],
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function is compiled for.
        unsafe { depthwise_planes_avx2(x, h, w, wt, bias, c, out, scratch) };
        return;
    }
    depthwise_planes_any(x, h, w, wt, bias, c, out, scratch);
}

macro_rules! specialised {
    ($simd:literal, $x:ident, $h:ident, $w:ident, $wt:ident, $bias:ident, $c:ident, $out:ident, $scratch:ident) => {
        match ($c.k, $c.stride) {
            (3, 1) => depthwise_planes_body::<$simd>(3, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (3, 2) => depthwise_planes_body::<$simd>(3, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (5, 1) => depthwise_planes_body::<$simd>(5, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (5, 2) => depthwise_planes_body::<$simd>(5, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (1, 1) => depthwise_planes_body::<$simd>(1, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (7, 1) => depthwise_planes_body::<$simd>(7, 1, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (7, 2) => depthwise_planes_body::<$simd>(7, 2, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
            (k, s) => depthwise_planes_body::<$simd>(k, s, $x, $h, $w, $wt, $bias, $c.relu, $out, $scratch),
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn depthwise_planes_avx2(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: &[f32],
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    specialised!(true, x, h, w, wt, bias, c, out, scratch)
}

#[allow(clippy::too_many_arguments)]
fn depthwise_planes_any(
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: &[f32],
    c: &Conv,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    specialised!(false, x, h, w, wt, bias, c, out, scratch)
}

/// Each channel's input is laid out zero-padded and split into `stride × stride` phases
/// (phase (qy, qx) holds padded pixels (qy + i·s, qx + j·s)), all `wq` wide. Output pixel
/// (oy, ox) of tap (ky, kx) then reads phase (ky mod s, kx mod s) at (oy + ky/s, ox + kx/s),
/// so each tap reads a row contiguously. Eight outputs of a row at a time sum all k·k taps in
/// a register and are stored once, ReLU applied (a tap at a time over the plane cost a load and
/// a store per tap, and a copy out). The layout and the taps' offsets are the same for every
/// channel of a layer, so they are worked out once.
/// `SIMD`: compiled inside an AVX2/FMA function.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn depthwise_planes_body<const SIMD: bool>(
    k: usize,
    s: usize,
    x: &[f32],
    h: usize,
    w: usize,
    wt: &[f32],
    bias: &[f32],
    relu_after: bool,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
) {
    let p = k / 2;
    let (ho, wo) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let (hq, wq) = ((h + 2 * p).div_ceil(s), (w + 2 * p).div_ceil(s));
    let phase_len = (hq + 1) * wq; // one spare row: the last taps run a few columns over
    // Every phase element is written once per channel (input value or padding zero): no memset.
    scratch.resize(phases_len(k, s, h, w), 0.0);
    let phases = &mut scratch[..];
    let start = |t: usize| {
        let (ky, kx) = (t / k, t % k);
        ((ky % s) * s + kx % s) * phase_len + (ky / s) * wq + kx / s
    };
    let g = Grid { ho, wo, wq, relu: relu_after };
    let kk = k * k;
    let channels = x.chunks_exact(h * w).zip(out.chunks_exact_mut(ho * wo)).zip(wt.chunks_exact(kk).zip(bias));
    macro_rules! each_channel {
        (|$plane:ident, $o:ident, $wc:ident, $b:ident| $body:expr) => {
            for (($plane, $o), ($wc, &$b)) in channels {
                match s {
                    1 => pad_plane::<SIMD>($plane, h, w, p, wq, phases),
                    2 => split_phases::<SIMD>($plane, h, w, p, hq, wq, phase_len, phases),
                    _ => gather_phases($plane, h, w, p, s, hq, wq, phase_len, phases),
                }
                $body
            }
        };
    }
    match k {
        1 => {
            let offs = tap_starts::<1>(start);
            each_channel!(|plane, o, wc, b| depthwise_taps::<SIMD, 1>(&offs, wc, b, phases, g, o))
        }
        3 => {
            let offs = tap_starts::<9>(start);
            each_channel!(|plane, o, wc, b| depthwise_taps::<SIMD, 9>(&offs, wc, b, phases, g, o))
        }
        5 => {
            let offs = tap_starts::<25>(start);
            each_channel!(|plane, o, wc, b| depthwise_taps::<SIMD, 25>(&offs, wc, b, phases, g, o))
        }
        7 => {
            let offs = tap_starts::<49>(start);
            each_channel!(|plane, o, wc, b| depthwise_taps::<SIMD, 49>(&offs, wc, b, phases, g, o))
        }
        _ => each_channel!(|plane, o, wc, b| {
            for (oy, orow) in o.chunks_exact_mut(wo).enumerate() {
                orow.fill(b);
                for (t, &wv) in wc.iter().enumerate() {
                    axpy_body(orow, wv, &phases[start(t) + oy * wq..][..wo]);
                }
                if relu_after {
                    relu(orow);
                }
            }
        }),
    }
}

/// Values of a plane's phases: `s × s` phases of `(hq + 1) × wq` (one spare row: the last
/// taps run a few columns over), then `WIDE` spare values (a row's last chunk of sixteen reads
/// past it).
fn phases_len(k: usize, s: usize, h: usize, w: usize) -> usize {
    let p = k / 2;
    let (hq, wq) = ((h + 2 * p).div_ceil(s), (w + 2 * p).div_ceil(s));
    s * s * (hq + 1) * wq + WIDE
}

/// Stride 1: the plane zero-padded by `p` on every side, `wq = w + 2p` wide. The rows are
/// short (4 to 56 values), so they are copied by vector moves in line: a `memcpy` call per row
/// cost as much as the copy.
#[inline(always)]
fn pad_plane<const SIMD: bool>(x: &[f32], h: usize, w: usize, p: usize, wq: usize, phases: &mut [f32]) {
    fill_zero::<SIMD>(&mut phases[..p * wq]);
    for (dst, row) in phases[p * wq..].chunks_exact_mut(wq).zip(x.chunks_exact(w)).take(h) {
        dst[..p].fill(0.0);
        copy_short::<SIMD>(row, &mut dst[p..p + w]);
        dst[p + w..].fill(0.0);
    }
    fill_zero::<SIMD>(&mut phases[(p + h) * wq..]);
}

/// `dst.copy_from_slice(src)`, by eight-value moves and a masked tail where `SIMD`.
#[inline(always)]
fn copy_short<const SIMD: bool>(src: &[f32], dst: &mut [f32]) {
    assert_eq!(src.len(), dst.len(), "copy: lengths");
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: `SIMD` only inside AVX2/FMA functions run on a CPU that has them; the
        // lengths are equal (above).
        unsafe { copy_short_avx2(src, dst) };
        return;
    }
    dst.copy_from_slice(src);
}

/// `dst.fill(0.0)`, as [`copy_short`].
#[inline(always)]
fn fill_zero<const SIMD: bool>(dst: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: as in `copy_short`.
        unsafe { fill_zero_avx2(dst) };
        return;
    }
    dst.fill(0.0);
}

/// Lanes below `rem` set, for a masked load or store of a row's last `rem` (< 8) values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn tail_mask(rem: usize) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    _mm256_cmpgt_epi32(_mm256_set1_epi32(rem as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn copy_short_avx2(src: &[f32], dst: &mut [f32]) {
    use std::arch::x86_64::*;
    let n = src.len().min(dst.len());
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    // SAFETY: every move lies inside 0..n. A short tail is moved as the last eight (or four)
    // values, overlapping the move before it: masked moves are slow on AMD's cores.
    unsafe {
        if n >= LANES {
            let mut i = 0;
            while i + LANES < n {
                _mm256_storeu_ps(d.add(i), _mm256_loadu_ps(s.add(i)));
                i += LANES;
            }
            _mm256_storeu_ps(d.add(n - LANES), _mm256_loadu_ps(s.add(n - LANES)));
        } else if n >= 4 {
            _mm_storeu_ps(d, _mm_loadu_ps(s));
            _mm_storeu_ps(d.add(n - 4), _mm_loadu_ps(s.add(n - 4)));
        } else {
            for i in 0..n {
                *d.add(i) = *s.add(i);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn fill_zero_avx2(dst: &mut [f32]) {
    use std::arch::x86_64::*;
    let (n, d) = (dst.len(), dst.as_mut_ptr());
    // SAFETY: as in `copy_short_avx2`.
    unsafe {
        if n >= LANES {
            let mut i = 0;
            while i + LANES < n {
                _mm256_storeu_ps(d.add(i), _mm256_setzero_ps());
                i += LANES;
            }
            _mm256_storeu_ps(d.add(n - LANES), _mm256_setzero_ps());
        } else if n >= 4 {
            _mm_storeu_ps(d, _mm_setzero_ps());
            _mm_storeu_ps(d.add(n - 4), _mm_setzero_ps());
        } else {
            for i in 0..n {
                *d.add(i) = 0.0;
            }
        }
    }
}

/// Stride 2: each input row's even and odd columns go to the two column phases of its row
/// phase (vectorised where the CPU has AVX2), padding zeros around them.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn split_phases<const SIMD: bool>(
    x: &[f32],
    h: usize,
    w: usize,
    p: usize,
    hq: usize,
    wq: usize,
    phase_len: usize,
    phases: &mut [f32],
) {
    // Padded column c + p lands in phase (c + p) % 2 at (c + p) / 2.
    let q_even = p % 2;
    let (j_even, j_odd) = (p / 2, p.div_ceil(2));
    let (n_even, n_odd) = (w.div_ceil(2), w / 2);
    for qy in 0..2 {
        for i in 0..hq + 1 {
            let input_row = (qy + 2 * i).checked_sub(p).filter(|&y| y < h);
            let row_of = |qx: usize| (qy * 2 + qx) * phase_len + i * wq;
            let (a, b) = (row_of(0), row_of(1));
            let (first, second) = phases.split_at_mut(b);
            let (r0, r1) = (&mut first[a..a + wq], &mut second[..wq]);
            let Some(y) = input_row else {
                r0.fill(0.0);
                r1.fill(0.0);
                continue;
            };
            let (even, odd) = if q_even == 0 { (r0, r1) } else { (r1, r0) };
            even[..j_even].fill(0.0);
            even[j_even + n_even..].fill(0.0);
            odd[..j_odd].fill(0.0);
            odd[j_odd + n_odd..].fill(0.0);
            let row = &x[y * w..(y + 1) * w];
            deinterleave::<SIMD>(row, &mut even[j_even..j_even + n_even], &mut odd[j_odd..j_odd + n_odd]);
        }
    }
}

/// `even[j] = row[2j]`, `odd[j] = row[2j + 1]`.
#[inline(always)]
fn deinterleave<const SIMD: bool>(row: &[f32], even: &mut [f32], odd: &mut [f32]) {
    assert!(even.len() == row.len().div_ceil(2) && odd.len() == row.len() / 2, "deinterleave: shapes");
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: `SIMD` only inside AVX2/FMA functions run on a CPU that has them; the
        // lengths are checked above.
        done = unsafe { deinterleave_avx2(row, even, odd) };
    }
    for j in done..even.len() {
        even[j] = row[2 * j];
    }
    for j in done..odd.len() {
        odd[j] = row[2 * j + 1];
    }
}

/// Sixteen values at a time; returns how many pairs it wrote.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn deinterleave_avx2(row: &[f32], even: &mut [f32], odd: &mut [f32]) -> usize {
    use std::arch::x86_64::*;
    let mut j = 0;
    while 2 * j + 16 <= row.len() {
        // SAFETY: 16 values from 2j are in `row`; 8 from j in `even` and `odd` (odd.len() ≥
        // row.len() / 2 ≥ j + 8).
        unsafe {
            let a = _mm256_loadu_ps(row.as_ptr().add(2 * j));
            let b = _mm256_loadu_ps(row.as_ptr().add(2 * j + 8));
            // [a0 a2 b0 b2 | a4 a6 b4 b6] → 64-bit lanes 0, 2, 1, 3 → [a0 a2 a4 a6 b0 b2 b4 b6].
            let e = _mm256_shuffle_ps::<0b10_00_10_00>(a, b);
            let o = _mm256_shuffle_ps::<0b11_01_11_01>(a, b);
            let e = _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(e)));
            let o = _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(o)));
            _mm256_storeu_ps(even.as_mut_ptr().add(j), e);
            _mm256_storeu_ps(odd.as_mut_ptr().add(j), o);
        }
        j += 8;
    }
    j
}

/// Any stride: phase (qy, qx) row i holds padded pixels (qy + i·s, qx + j·s).
#[allow(clippy::too_many_arguments)]
fn gather_phases(
    x: &[f32],
    h: usize,
    w: usize,
    p: usize,
    s: usize,
    hq: usize,
    wq: usize,
    phase_len: usize,
    phases: &mut [f32],
) {
    for qy in 0..s {
        for i in 0..hq + 1 {
            let input_row = (qy + i * s).checked_sub(p).filter(|&y| y < h);
            for qx in 0..s {
                let dst = &mut phases[(qy * s + qx) * phase_len + i * wq..][..wq];
                dst.fill(0.0);
                let Some(y) = input_row else { continue };
                let row = &x[y * w..(y + 1) * w];
                for (j, d) in dst.iter_mut().enumerate() {
                    // Padded column qx + j·s is input column qx + j·s − p.
                    if let Some(v) = (qx + j * s).checked_sub(p).and_then(|c| row.get(c)) {
                        *d = *v;
                    }
                }
            }
        }
    }
}

/// Each tap's start in the phases, as an array the tap loop unrolls over.
#[inline(always)]
fn tap_starts<const T: usize>(start: impl Fn(usize) -> usize) -> [usize; T] {
    let mut offs = [0usize; T];
    for (t, o) in offs.iter_mut().enumerate() {
        *o = start(t);
    }
    offs
}

/// Outputs summed in one register: eight `f32` in an AVX2 register.
const LANES: usize = 8;

/// Sixteen in an AVX-512 register: rows at least [`WIDE_FROM`] wide take those.
const WIDE: usize = 16;
const WIDE_FROM: usize = 12;

/// The output grid of a depthwise plane: `ho × wo`, read from phases `wq` wide.
#[derive(Clone, Copy)]
struct Grid {
    ho: usize,
    wo: usize,
    wq: usize,
    relu: bool,
}

/// `out[oy, ox] = bias + Σ_t wt[t] · src[offs[t] + oy·wq + ox]` (then ReLU), eight outputs
/// of a row at a time, each stored once.
#[inline(always)]
fn depthwise_taps<const SIMD: bool, const T: usize>(
    offs: &[usize; T],
    wt: &[f32],
    bias: f32,
    src: &[f32],
    g: Grid,
    out: &mut [f32],
) {
    // The last row's last chunk reads WIDE − 1 values past its end at most.
    let span = (g.ho - 1) * g.wq + g.wo.next_multiple_of(WIDE);
    assert!(
        out.len() == g.ho * g.wo && wt.len() >= T && offs.iter().all(|&o| o + span <= src.len()),
        "depthwise taps: shapes"
    );
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        if g.wo >= WIDE_FROM && avx512() {
            // SAFETY: the CPU has AVX-512F (checked); every load and store is in bounds.
            unsafe { depthwise_taps_avx512(offs, wt, bias, src, g, out) };
            return;
        }
        // SAFETY: `SIMD` is set only inside functions compiled for AVX2/FMA, called once the
        // CPU was found to have them; every load and store is in bounds (the assert above).
        unsafe { depthwise_taps_avx2(offs, wt, bias, src, g, out) };
        return;
    }
    let mut w = [0.0f32; T];
    w.copy_from_slice(&wt[..T]);
    for (oy, orow) in out.chunks_exact_mut(g.wo).enumerate() {
        for (ci, chunk) in orow.chunks_mut(LANES).enumerate() {
            let base = oy * g.wq + ci * LANES;
            let mut v = [bias; LANES];
            for (&o, &wv) in offs.iter().zip(&w) {
                let x = &src[o + base..][..LANES];
                for l in 0..LANES {
                    v[l] += wv * x[l];
                }
            }
            for (d, &x) in chunk.iter_mut().zip(&v) {
                *d = if g.relu { x.max(0.0) } else { x };
            }
        }
    }
}

/// The register-summed taps for one vector width: `$lanes` outputs of a row at a time, a masked
/// store for the row's tail.
macro_rules! depthwise_taps_simd {
    ($name:ident, $feature:literal, $lanes:expr, $vec:ty, $set1:ident, $zero:ident, $load:ident,
     $fma:ident, $max:ident, $store:ident, $mstore:ident, |$rem:ident| $mask:expr) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[inline]
        unsafe fn $name<const T: usize>(
            offs: &[usize; T],
            wt: &[f32],
            bias: f32,
            src: &[f32],
            g: Grid,
            out: &mut [f32],
        ) {
            use std::arch::x86_64::*;
            let mut w: [$vec; T] = [$zero(); T];
            for (v, &x) in w.iter_mut().zip(wt) {
                *v = $set1(x);
            }
            let (b, zero) = ($set1(bias), $zero());
            let $rem = g.wo % $lanes;
            let tail = $mask;
            let (src, dst) = (src.as_ptr(), out.as_mut_ptr());
            for oy in 0..g.ho {
                let mut ox = 0;
                while ox < g.wo {
                    let base = oy * g.wq + ox;
                    let mut v = b;
                    for t in 0..T {
                        // SAFETY: offs[t] + base + lanes <= src.len() (checked by the caller).
                        v = $fma(w[t], unsafe { $load(src.add(offs[t] + base)) }, v);
                    }
                    if g.relu {
                        v = $max(v, zero);
                    }
                    // SAFETY: a whole chunk lies inside the row; a partial one stores `rem` lanes.
                    unsafe {
                        let at = dst.add(oy * g.wo + ox);
                        if ox + $lanes <= g.wo {
                            $store(at, v);
                        } else {
                            $mstore(at, tail, v);
                        }
                    }
                    ox += $lanes;
                }
            }
        }
    };
}

depthwise_taps_simd!(
    depthwise_taps_avx2,
    "avx2,fma",
    LANES,
    __m256,
    _mm256_set1_ps,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_fmadd_ps,
    _mm256_max_ps,
    _mm256_storeu_ps,
    _mm256_maskstore_ps,
    |rem| tail_mask(rem)
);
depthwise_taps_simd!(
    depthwise_taps_avx512,
    "avx512f",
    WIDE,
    __m512,
    _mm512_set1_ps,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_fmadd_ps,
    _mm512_max_ps,
    _mm512_storeu_ps,
    _mm512_mask_storeu_ps,
    |rem| ((1u32 << rem) - 1) as __mmask16
);

/// Whether the CPU has AVX-512F (cached by the standard library).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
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
    let mut y = vec![0.0; out];
    matvec_rows(w, b, x, 0, &mut y);
    y
}

/// [`matvec`], its rows split over a pool when it is big enough: the squeeze-excite and
/// projection weights are megabytes read once per frame, so two cores read them twice as fast.
pub fn matvec_on(w: &[f32], b: Option<&[f32]>, x: &[f32], out: usize, pool: Option<&SpinPool>) -> Vec<f32> {
    let mut y = vec![0.0; out];
    match pool {
        Some(pool) if out * x.len() >= PARALLEL_MACS / 4 => {
            let per_block = out.div_ceil(pool.width());
            let blocks: Vec<Mutex<&mut [f32]>> = y.chunks_mut(per_block).map(Mutex::new).collect();
            pool.run(&|i| {
                if let Some(block) = blocks.get(i) {
                    let mut o = block.lock().unwrap_or_else(|e| e.into_inner());
                    matvec_rows(w, b, x, i * per_block, &mut o);
                }
            });
        }
        _ => matvec_rows(w, b, x, 0, &mut y),
    }
    y
}

/// Rows `r0 .. r0 + y.len()` of `W x + b` into `y`.
fn matvec_rows(w: &[f32], b: Option<&[f32]>, x: &[f32], r0: usize, y: &mut [f32]) {
    let n = x.len();
    for (i, v) in y.iter_mut().enumerate() {
        let o = r0 + i;
        *v = dot(&w[o * n..(o + 1) * n], x) + b.map_or(0.0, |b| b[o]);
    }
}

/// Most vectors [`matvec_many`] takes per pass over the weights.
pub const MANY: usize = 4;

/// `W x + b` for several vectors at once (`xs`, each as long as a row of `W`), reading each
/// row of `W` once for up to [`MANY`] of them. The squeeze-excite and projection weights are
/// megabytes a frame, read from beyond the core's cache; frames run together read them once.
/// Each result equals [`matvec`]'s bit for bit (the same order of additions).
pub fn matvec_many(w: &[f32], b: Option<&[f32]>, xs: &[&[f32]], out: usize) -> Vec<Vec<f32>> {
    let mut ys = vec![vec![0.0; out]; xs.len()];
    for (xs, ys) in xs.chunks(MANY).zip(ys.chunks_mut(MANY)) {
        match xs.len() {
            1 => many_rows::<1>(w, b, xs, ys),
            2 => many_rows::<2>(w, b, xs, ys),
            3 => many_rows::<3>(w, b, xs, ys),
            _ => many_rows::<MANY>(w, b, xs, ys),
        }
    }
    ys
}

/// `V` vectors through every row of `W`, with AVX2/FMA where the CPU has them.
fn many_rows<const V: usize>(w: &[f32], b: Option<&[f32]>, xs: &[&[f32]], ys: &mut [Vec<f32>]) {
    let n = xs[0].len();
    assert!(
        xs.len() == V && ys.len() == V && xs.iter().all(|x| x.len() == n) && ys.iter().all(|y| w.len() >= y.len() * n),
        "matvec_many: shapes"
    );
    let xs: [&[f32]; V] = std::array::from_fn(|v| xs[v]);
    for o in 0..ys[0].len() {
        let row = &w[o * n..(o + 1) * n];
        let dots = dots_many::<V>(row, &xs);
        for (y, d) in ys.iter_mut().zip(dots) {
            y[o] = d + b.map_or(0.0, |b| b[o]);
        }
    }
}

/// `[a · x for x in xs]`, each equal to [`dot`]'s, with AVX2/FMA where the CPU has them.
#[inline]
fn dots_many<const V: usize>(a: &[f32], xs: &[&[f32]; V]) -> [f32; V] {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function is compiled for; every vector
        // is as long as `a` (checked by the caller, `many_rows`).
        return unsafe { dots_many_avx2(a, xs) };
    }
    std::array::from_fn(|v| dot_body(a, xs[v]))
}

/// [`dot_body`]'s sixteen lanes for `V` vectors at once, each chunk of `a` loaded once; the
/// lanes are summed in `dot_body`'s order, so each result is the same to the bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dots_many_avx2<const V: usize>(a: &[f32], xs: &[&[f32]; V]) -> [f32; V] {
    use std::arch::x86_64::*;
    let n = a.len();
    let body = n - n % 16;
    let mut acc = [[_mm256_setzero_ps(); 2]; V];
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= body <= n, and every vector is n long (the caller's contract).
        unsafe {
            let (w0, w1) = (_mm256_loadu_ps(a.as_ptr().add(i)), _mm256_loadu_ps(a.as_ptr().add(i + 8)));
            for v in 0..V {
                let x = xs[v].as_ptr().add(i);
                acc[v][0] = _mm256_fmadd_ps(w0, _mm256_loadu_ps(x), acc[v][0]);
                acc[v][1] = _mm256_fmadd_ps(w1, _mm256_loadu_ps(x.add(8)), acc[v][1]);
            }
        }
        i += 16;
    }
    std::array::from_fn(|v| {
        let mut lanes = [0.0f32; 16];
        // SAFETY: `lanes` holds sixteen values.
        unsafe {
            _mm256_storeu_ps(lanes.as_mut_ptr(), acc[v][0]);
            _mm256_storeu_ps(lanes.as_mut_ptr().add(8), acc[v][1]);
        }
        let tail: f32 = a[body..].iter().zip(&xs[v][body..]).map(|(x, y)| x * y).sum();
        lanes.iter().sum::<f32>() + tail
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matvec_many_equals_matvec_for_each_vector() {
        // Rows of 37: two chunks of sixteen and a tail.
        let (rows, n) = (9, 37);
        let w: Vec<f32> = (0..rows * n).map(|i| ((i * 31) % 23) as f32 / 7.0 - 1.5).collect();
        let b: Vec<f32> = (0..rows).map(|i| i as f32 * 0.25).collect();
        let xs: Vec<Vec<f32>> =
            (0..6).map(|k| (0..n).map(|i| ((i + 3 * k) % 11) as f32 / 5.0 - 1.0).collect()).collect();
        let refs: Vec<&[f32]> = xs.iter().map(Vec::as_slice).collect();
        let many = matvec_many(&w, Some(&b), &refs, rows);
        assert_eq!(many.len(), 6);
        for (got, x) in many.iter().zip(&xs) {
            assert_eq!(got, &matvec(&w, Some(&b), x, rows));
        }
    }
}
