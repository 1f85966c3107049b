//! Inference on plain `f32` buffers: the glue the CLI, the benchmarks and the stream use.

use burn::prelude::*;
use burn::tensor::TensorData;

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

/// Averages rows of logits with their mirror images' (`mirrored`, the same rows of the
/// mirrored input), reading the mirror's class `mirror[i]` as class `i`.
pub fn average_mirrored(logits: &mut [f32], mirrored: &[f32], mirror: &[usize]) {
    let k = mirror.len().max(1);
    for (row, m) in logits.chunks_exact_mut(k).zip(mirrored.chunks_exact(k)) {
        for (i, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (*v + m[mirror[i]]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        // Three classes, 1 ⇄ 2 under the mirror; two rows.
        let mut l = vec![1.0, 4.0, 0.0, 2.0, 2.0, 2.0];
        let m = vec![3.0, 0.0, 2.0, 0.0, 6.0, 0.0];
        average_mirrored(&mut l, &m, &[0, 2, 1]);
        assert_eq!(l, vec![2.0, 3.0, 0.0, 1.0, 1.0, 4.0]);
    }
}
