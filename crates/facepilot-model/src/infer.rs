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
