//! A model's logits on the evaluation windows of a data set, read as the stream reads them.

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::{Readout, cpu, values};
use rayon::prelude::*;

use crate::clips::{ClipSet, Sampling};

/// Logits of the evaluation windows of `idx`, with the fast inference path, read as the config's
/// [`GbaConfig::readout`] says: each window's logits averaged with those of its views (mirrored,
/// zoomed) of the window one frame earlier, as the stream runs them, plus its bias.
pub fn predict_windows(
    net: &FastGba,
    set: &ClipSet,
    sampling: Sampling,
    idx: &[usize],
    batch: usize,
    readout: &Readout,
) -> Vec<f32> {
    predict_windows_earlier(net, set, sampling, idx, batch, readout, 0)
}

/// [`predict_windows`] of the windows ending `earlier` frames before the evaluation windows
/// (their views' another frame before): a model's partner is read so, a frame behind, as the
/// stream reads it (`facepilot_vision::reader`).
pub fn predict_windows_earlier(
    net: &FastGba,
    set: &ClipSet,
    sampling: Sampling,
    idx: &[usize],
    batch: usize,
    readout: &Readout,
    earlier: usize,
) -> Vec<f32> {
    let device = cpu();
    let s = set.size;
    let shape = |n: usize| [n, sampling.frames, 3, s, s];
    let per = sampling.frames * 3 * s * s;
    let window = |x: &mut [f32], chunk: &[usize], back: usize| {
        x.par_chunks_exact_mut(per).zip(chunk.par_iter()).for_each(|(dst, &i)| {
            let clip = &set.clips[i];
            sampling.fill(clip, s, sampling.eval_start(clip).saturating_sub(back), dst);
        });
    };
    let mut out = Vec::new();
    for chunk in idx.chunks(batch.max(1)) {
        let mut x = vec![0f32; chunk.len() * per];
        window(&mut x, chunk, earlier);
        let mut logits =
            values(net.forward(Tensor::from_data(TensorData::new(x.clone(), shape(chunk.len())), &device)));
        for view in &readout.views {
            // The extra views' windows end a frame earlier, as the stream has them (see its docs).
            window(&mut x, chunk, earlier + 1);
            x.par_chunks_exact_mut(per).for_each(|dst| view.apply(dst, s));
            let v = values(net.forward(Tensor::from_data(TensorData::new(x.clone(), shape(chunk.len())), &device)));
            readout.add(&mut logits, view, &v);
        }
        readout.finish(&mut logits);
        out.extend(logits);
    }
    out
}
