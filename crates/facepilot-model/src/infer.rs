//! Inference on plain `f32` buffers: the glue the CLI, the benchmarks and the stream use.

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_gestures::Augment;

use crate::error::{ModelError, Result};
use crate::gba::Gba;

/// The CPU device (burn's Flex backend).
pub fn cpu() -> Device {
    Device::flex()
}

/// Caps the compute threads (rayon's global pool); call once, before any tensor work.
/// Returns false when the pool was already built.
pub fn set_threads(threads: usize) -> bool {
    rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build_global().is_ok()
}

/// A `[B, T, 3, S, S]` clip tensor from values, checking the shape.
pub fn clip_tensor(values: Vec<f32>, shape: &[usize], device: &Device) -> Result<Tensor<5>> {
    let [b, t, c, h, w] = <[usize; 5]>::try_from(shape)
        .map_err(|_| ModelError::Shape(format!("a clip must be (B, T, 3, S, S), got {shape:?}")))?;
    if c != 3 || h != w || h < 32 || b == 0 || t == 0 {
        return Err(ModelError::Shape(format!("a clip must be (B, T, 3, S, S) with S ≥ 32, got {shape:?}")));
    }
    if values.len() != b * t * c * h * w {
        return Err(ModelError::Shape(format!("{} values for shape {shape:?}", values.len())));
    }
    Ok(Tensor::from_data(TensorData::new(values, [b, t, c, h, w]), device))
}

/// A tensor's values as `f32`, row-major.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec().unwrap_or_default()
}

/// Rows of a 2-D tensor.
pub fn rows(t: Tensor<2>) -> Vec<Vec<f32>> {
    let [_, k] = t.dims();
    let v = values(t);
    v.chunks(k.max(1)).map(|c| c.to_vec()).collect()
}

/// Numerically stable softmax of one row.
pub fn softmax_row(logits: &[f32]) -> Vec<f32> {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = logits.iter().map(|&x| (x - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.into_iter().map(|x| x / s).collect()
}

/// Two networks' readings of the same windows fused: for each row of `k` logits, `(1 - w)`
/// times `a`'s log-probabilities plus `w` times `b`'s (a weighted geometric mean of the two
/// distributions), times `gain` (1: that mean; 2: the product of the two), which are the fused
/// reading's logits. Probabilities may stand in for logits as their logarithms.
pub fn fuse_rows(a: &[f32], b: &[f32], k: usize, w: f32, gain: f32) -> Vec<f32> {
    fn log_softmax(row: &[f32]) -> impl Iterator<Item = f32> + '_ {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let log_sum = row.iter().map(|&x| (x - m).exp()).sum::<f32>().ln() + m;
        row.iter().map(move |&x| x - log_sum)
    }
    let mut out = Vec::with_capacity(a.len());
    for (ra, rb) in a.chunks_exact(k).zip(b.chunks_exact(k)) {
        out.extend(log_softmax(ra).zip(log_softmax(rb)).map(|(x, y)| gain * ((1.0 - w) * x + w * y)));
    }
    out
}

/// Index of the largest value (the first of equals; 0 for an empty row).
pub fn argmax(row: &[f32]) -> usize {
    row.iter().enumerate().fold(0, |b, (i, v)| if *v > row[b] { i } else { b })
}

/// Logits of clips given as `(values, shape)`, on a folded copy of `net`.
pub fn predict(net: &Gba, values: Vec<f32>, shape: &[usize], device: &Device) -> Result<Vec<Vec<f32>>> {
    let clip = clip_tensor(values, shape, device)?;
    Ok(rows(net.forward(clip)))
}

/// Mirrors images left–right in place: `values` is whole planes of `size × size`, row-major
/// (a `[.., 3, S, S]` clip or frame).
pub fn mirror_planes(values: &mut [f32], size: usize) {
    for row in values.chunks_exact_mut(size.max(1)) {
        row.reverse();
    }
}

/// A transformed copy of the input that inference classifies beside the input itself
/// ([`GbaConfig::extra_views`](crate::GbaConfig::extra_views)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtraView {
    /// Mirrored left–right (its `blink_left` and `blink_right` read back as each other).
    pub mirror: bool,
    /// Zoomed about the centre by this factor (1: not zoomed), resampled as training's scale
    /// augmentation does it.
    pub zoom: f32,
}

impl ExtraView {
    /// Transforms whole planes of `size × size` in place (a `[.., 3, S, S]` clip or frame).
    pub fn apply(&self, values: &mut [f32], size: usize) {
        if self.zoom != 1.0 {
            Augment { scale: self.zoom, ..Augment::identity() }.apply(values, size);
        }
        if self.mirror {
            mirror_planes(values, size);
        }
    }
}

/// Adds rows of a view's logits to `sum`, reading a mirrored view's class `mirror[i]` as class
/// `i` (`mirror`: [`GbaConfig::mirrored_classes`](crate::GbaConfig::mirrored_classes)).
fn add_view(sum: &mut [f32], view: &[f32], mirrored: bool, mirror: &[usize]) {
    let k = mirror.len().max(1);
    for (row, v) in sum.chunks_exact_mut(k).zip(view.chunks_exact(k)) {
        for (i, s) in row.iter_mut().enumerate() {
            *s += v[if mirrored { mirror[i] } else { i }];
        }
    }
}

/// Divides summed logits by the number of views: their mean.
fn mean_of_views(sum: &mut [f32], views: usize) {
    let n = views.max(1) as f32;
    sum.iter_mut().for_each(|v| *v /= n);
}

/// How a config reads a window ([`GbaConfig::readout`](crate::GbaConfig::readout)): the extra
/// views averaged with it, how a mirrored view's classes read back, and a bias per class added
/// to the mean (empty: none).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Readout {
    /// The views classified besides the window itself.
    pub views: Vec<ExtraView>,
    /// For each class, the class its mirror image is.
    pub mirror: Vec<usize>,
    /// Added to each row of mean logits, one value a class.
    pub bias: Vec<f32>,
}

impl Readout {
    /// Adds a view's logits (rows) to the running sum, its classes read back if mirrored.
    pub fn add(&self, sum: &mut [f32], view: &ExtraView, logits: &[f32]) {
        add_view(sum, logits, view.mirror, &self.mirror);
    }

    /// Turns the sum of the window's logits and every view's into the readout: their mean plus
    /// the bias.
    pub fn finish(&self, sum: &mut [f32]) {
        mean_of_views(sum, 1 + self.views.len());
        if !self.bias.is_empty() {
            for row in sum.chunks_exact_mut(self.bias.len()) {
                row.iter_mut().zip(&self.bias).for_each(|(v, b)| *v += b);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fused_reading_weighs_the_two_distributions() {
        // Shifting a row's logits leaves its distribution, and so the fusion, as it was.
        let (a, b) = ([2.0f32, 0.0, -1.0], [0.0f32, 3.0, 0.0]);
        let fused = fuse_rows(&a, &b, 3, 0.25, 1.0);
        let shifted = fuse_rows(&a.map(|x| x + 7.0), &b.map(|x| x - 2.0), 3, 0.25, 1.0);
        for (x, y) in fused.iter().zip(&shifted) {
            assert!((x - y).abs() < 1e-5, "{fused:?} vs {shifted:?}");
        }
        let (pa, pb, pf) = (softmax_row(&a), softmax_row(&b), softmax_row(&fused));
        for i in 0..3 {
            let want = pa[i].powf(0.75) * pb[i].powf(0.25);
            let norm: f32 = (0..3).map(|j| pa[j].powf(0.75) * pb[j].powf(0.25)).sum();
            assert!((pf[i] - want / norm).abs() < 1e-5, "{pf:?}");
        }
        // a's class wins at a small share of b, b's at a large one; two rows are fused apart.
        assert_eq!(argmax(&fuse_rows(&a, &b, 3, 0.1, 1.0)), 0);
        assert_eq!(argmax(&fuse_rows(&a, &b, 3, 0.9, 1.0)), 1);
        let two = fuse_rows(&[a, b].concat(), &[b, a].concat(), 3, 0.25, 1.0);
        assert_eq!((argmax(&two[..3]), argmax(&two[3..])), (0, 1));
        // A gain scales the fused log-probabilities: the same top class, surer above 1; at 2 with
        // equal shares, the product of the two distributions.
        let (sure, unsure) =
            (softmax_row(&fuse_rows(&a, &b, 3, 0.25, 1.5)), softmax_row(&fuse_rows(&a, &b, 3, 0.25, 0.5)));
        assert_eq!((argmax(&sure), argmax(&unsure)), (argmax(&pf), argmax(&pf)));
        assert!(
            sure[argmax(&pf)] > pf[argmax(&pf)] && unsure[argmax(&pf)] < pf[argmax(&pf)],
            "{sure:?} {pf:?} {unsure:?}"
        );
        let product = softmax_row(&fuse_rows(&a, &b, 3, 0.5, 2.0));
        let norm: f32 = (0..3).map(|j| pa[j] * pb[j]).sum();
        for i in 0..3 {
            assert!((product[i] - pa[i] * pb[i] / norm).abs() < 1e-5, "{product:?}");
        }
    }

    #[test]
    fn mirroring_reverses_each_row_and_twice_is_the_identity() {
        let orig: Vec<f32> = (0..2 * 3 * 3).map(|v| v as f32).collect();
        let mut v = orig.clone();
        mirror_planes(&mut v, 3);
        assert_eq!(&v[..6], &[2.0, 1.0, 0.0, 5.0, 4.0, 3.0]);
        mirror_planes(&mut v, 3);
        assert_eq!(v, orig);
    }

    #[test]
    fn the_mirror_views_classes_are_mapped_back_before_averaging() {
        // Three classes, 1 ⇄ 2 under the mirror; two rows; the plain view, then the mirror's.
        let mut sum = vec![1.0, 4.0, 0.0, 2.0, 2.0, 2.0];
        add_view(&mut sum, &[3.0, 0.0, 2.0, 0.0, 6.0, 0.0], true, &[0, 2, 1]);
        mean_of_views(&mut sum, 2);
        assert_eq!(sum, vec![2.0, 3.0, 0.0, 1.0, 1.0, 4.0]);
        // An unmirrored view adds class to class.
        add_view(&mut sum, &[1.0, 0.0, 3.0, 2.0, 2.0, 2.0], false, &[0, 2, 1]);
        assert_eq!(sum, vec![3.0, 3.0, 3.0, 3.0, 3.0, 6.0]);
    }

    #[test]
    fn a_readout_is_the_views_mean_plus_the_bias() {
        let r = Readout {
            views: vec![ExtraView { mirror: true, zoom: 1.0 }],
            mirror: vec![0, 2, 1],
            bias: vec![0.5, 0.0, 0.0],
        };
        let mut sum = vec![1.0, 4.0, 0.0];
        r.add(&mut sum, &r.views[0].clone(), &[3.0, 0.0, 2.0]);
        r.finish(&mut sum);
        assert_eq!(sum, vec![2.5, 3.0, 0.0]);
        let mut plain = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        Readout::default().finish(&mut plain);
        assert_eq!(plain, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "no views, no bias: the logits as they are");
    }

    #[test]
    fn a_zoomed_view_magnifies_about_the_centre_and_mirrors_after() {
        // One 8 × 8 plane, a bright column right of centre: zooming pushes it outwards.
        let size = 8;
        let mut plane = vec![0f32; size * size];
        (0..size).for_each(|y| plane[y * size + 5] = 1.0);
        let lit = |v: &[f32]| (0..size).filter(|&x| v[2 * size + x] > 0.5).collect::<Vec<_>>();
        let mut zoomed = plane.clone();
        ExtraView { mirror: false, zoom: 1.5 }.apply(&mut zoomed, size);
        assert_eq!(lit(&plane), vec![5]);
        assert_eq!(lit(&zoomed), vec![5, 6]);
        let mut both = plane.clone();
        ExtraView { mirror: true, zoom: 1.5 }.apply(&mut both, size);
        let mirrored: Vec<usize> = lit(&zoomed).iter().rev().map(|x| size - 1 - x).collect();
        assert_eq!(lit(&both), mirrored);
        let mut same = plane.clone();
        ExtraView { mirror: false, zoom: 1.0 }.apply(&mut same, size);
        assert_eq!(same, plane);
    }
}
