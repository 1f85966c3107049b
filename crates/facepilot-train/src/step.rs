//! One optimisation step: a batch of windows (normalised, augmented), the weighted
//! cross-entropy, its gradients computed in shards on threads of their own, and Adam.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::augment;
use facepilot_data::rng::Rng;
use facepilot_model::infer::{argmax, cpu, values};
use rayon::prelude::*;

use crate::clips::{ClipSet, Sampling};

/// How training windows are varied ([`fill_batch`]); the default varies nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Variation {
    /// The jitter and the flip (`augment::apply_random`).
    pub augment: bool,
    /// [`TrainOptions::idle_windows`](crate::TrainOptions::idle_windows).
    pub idle_windows: f32,
    /// [`TrainOptions::backdrop`](crate::TrainOptions::backdrop).
    pub backdrop: f32,
    /// [`TrainOptions::camera_look`](crate::TrainOptions::camera_look).
    pub camera_look: f32,
    /// [`TrainOptions::reshape`](crate::TrainOptions::reshape).
    pub reshape: f32,
    /// [`TrainOptions::luma_gain`](crate::TrainOptions::luma_gain).
    pub luma_gain: f32,
}

/// Writes the normalised, augmented windows of `idx` and their labels.
pub fn fill_batch(
    set: &ClipSet,
    sampling: Sampling,
    idx: &[usize],
    variation: Variation,
    rng_seed: u64,
    train: bool,
) -> (Vec<f32>, Vec<i64>) {
    let Variation { augment, idle_windows, backdrop, camera_look, reshape, luma_gain } = variation;
    let s = set.size;
    let neutral = set.classes.iter().position(|c| c == "neutral");
    let per = sampling.frames * 3 * s * s;
    let mut x = vec![0f32; idx.len() * per];
    let labels: Vec<i64> = x
        .par_chunks_exact_mut(per)
        .zip(idx.par_iter())
        .enumerate()
        .map(|(k, (dst, &i))| {
            let clip = &set.clips[i];
            let mut rng = Rng::derive(rng_seed, i as u64, k as u64);
            let idle = match neutral {
                Some(n) if train && clip.label != n && idle_windows > 0.0 && rng.chance(idle_windows) => {
                    sampling.idle_start(clip, &mut rng).map(|start| (start, n))
                }
                _ => None,
            };
            let (start, label) = match idle {
                Some(w) => w,
                None if train => (sampling.train_start(clip, &mut rng), clip.label),
                None => (sampling.eval_start(clip), clip.label),
            };
            sampling.fill(clip, s, start, dst);
            let label = if augment { augment::apply_random(&mut rng, dst, s, &set.classes, label) } else { label };
            // Drawn only when on, so that runs without it draw what they always did.
            if train && backdrop > 0.0 && rng.chance(backdrop) {
                augment::backdrop(&mut rng, dst, s);
            }
            if train && camera_look > 0.0 && rng.chance(camera_look) {
                augment::camera_look(&mut rng, dst, s);
            }
            if train && reshape > 0.0 && rng.chance(reshape) {
                augment::reshape(&mut rng, dst, s);
            }
            if train && luma_gain > 0.0 && rng.chance(luma_gain) {
                augment::luma_gain(&mut rng, dst, s);
            }
            label as i64
        })
        .collect();
    (x, labels)
}

/// The weight of a row labelled `y` (`class_weights` empty: 1).
fn row_weight(class_weights: &[f32], y: i64) -> f32 {
    class_weights.get(y as usize).copied().unwrap_or(1.0)
}

/// Cross-entropy of logits rows against labels (plain floats), each row weighted by its class's
/// weight (`class_weights` empty: all 1): the weighted sum, the sum of the weights and the
/// correct count.
pub fn loss_and_correct(logits: &[f32], k: usize, labels: &[i64], class_weights: &[f32]) -> (f64, f64, usize) {
    let (mut loss, mut weight) = (0.0, 0.0);
    let mut correct = 0;
    for (row, &y) in logits.chunks_exact(k).zip(labels) {
        let w = row_weight(class_weights, y) as f64;
        let m = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let lse = m + row.iter().map(|v| (v - m).exp()).sum::<f32>().ln();
        loss += w * (lse - row[y as usize]) as f64;
        weight += w;
        correct += (argmax(row) == y as usize) as usize;
    }
    (loss, weight, correct)
}

/// The gradients of the mean cross-entropy of `forward(model, x)` against `labels` (`x` of shape
/// `shape`, rows first), with the summed loss (the rows times their mean) and the correct count.
/// `class_weights`, one per class or empty for all 1, weight each row by its label's class; the
/// mean is over the whole batch's weights.
///
/// The batch is split into `shards` parts whose forward and backward passes run on threads of
/// their own: burn's CPU operations alone keep only about 1.2 of this machine's 2 cores busy.
/// Each shard works on a fork of `model` (fresh autograd leaves, the same parameter ids), its
/// loss weighted by its share of the rows, so the summed gradients are the whole batch's mean
/// gradient. BatchNorm normalises each shard by its own statistics (as data-parallel PyTorch
/// does without SyncBatchNorm); its running statistics are averaged over the shards: each
/// shard's update starts from the same value, and the average is taken once every shard has
/// updated, so they do not depend on which thread got there first.
pub fn sharded_grads<M, const D: usize, F>(
    model: &M,
    class_weights: &[f32],
    x: &[f32],
    shape: [usize; D],
    labels: &[i64],
    shards: usize,
    forward: F,
) -> (GradientsParams, f64, usize)
where
    M: Module + Clone + Send,
    F: Fn(&M, Tensor<D>) -> Tensor<2> + Sync,
{
    let rows = shape[0].max(1);
    let per = x.len() / rows;
    let chunk = rows.div_ceil(shards.clamp(1, rows));
    let row_weights: Vec<f32> = labels.iter().map(|&y| row_weight(class_weights, y)).collect();
    let total_weight: f32 = row_weights.iter().sum();
    // The model's own device: autodiff tracking is part of it.
    let device = model.devices().into_iter().next().unwrap_or_else(|| cpu().autodiff());
    let run = |m: M, lo: usize, hi: usize| {
        let m = m.fork(&device);
        let mut dims = shape;
        dims[0] = hi - lo;
        let xt = Tensor::<D>::from_data(TensorData::new(x[lo * per..hi * per].to_vec(), dims), &device);
        let logits = forward(&m, xt);
        let ys = &labels[lo..hi];
        let targets = Tensor::<2, Int>::from_data(TensorData::new(ys.to_vec(), [hi - lo, 1]), &device);
        let w = Tensor::<2>::from_data(TensorData::new(row_weights[lo..hi].to_vec(), [hi - lo, 1]), &device);
        // This shard's part of the batch's weighted mean of −log p(label).
        let picked = burn::tensor::activation::log_softmax(logits.clone(), 1).gather(1, targets);
        let loss = (picked * w).sum().neg().div_scalar(total_weight as f64);
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        let k = logits.dims()[1];
        let (l, _, c) = loss_and_correct(&values(logits.detach()), k, ys, class_weights);
        (grads, l, c)
    };
    let bounds: Vec<(usize, usize)> = (0..rows).step_by(chunk).map(|lo| (lo, (lo + chunk).min(rows))).collect();
    let parts: Vec<(GradientsParams, f64, usize)> = std::thread::scope(|scope| {
        let handles: Vec<_> = bounds[1..]
            .iter()
            .map(|&(lo, hi)| {
                let m = model.clone();
                let run = &run;
                scope.spawn(move || run(m, lo, hi))
            })
            .collect();
        let mut parts = vec![run(model.clone(), bounds[0].0, bounds[0].1)];
        // A shard that panicked is a bug in burn or here: raise it again on this thread.
        parts.extend(handles.into_iter().map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))));
        parts
    });
    // burn's running state keeps an update per thread and averages them when a thread that has
    // one reads or updates it again: left pending, the next step's first shard would start from
    // the average and the other from the value before it, by timing, and the same seed would
    // train a different model each time. Averaged here, once both shards have updated (two
    // shards' sum is the same in either order), every step starts with nothing pending.
    sync_running_stats(model);
    let mut acc = burn::optim::GradientsAccumulator::<M>::new();
    let (mut loss, mut correct) = (0.0, 0);
    for (g, l, c) in parts {
        acc.accumulate(model, g);
        loss += l;
        correct += c;
    }
    (acc.grads(), loss * rows as f64 / (total_weight as f64).max(f64::MIN_POSITIVE), correct)
}

/// Folds every thread's pending running-statistics update (BatchNorm's) into the value that
/// `model` and its clones share.
fn sync_running_stats<M: Module>(model: &M) {
    let _ = model.valid();
}

/// One Adam step on [`sharded_grads`]; returns the updated model, the summed loss and the
/// correct count of the batch.
#[allow(clippy::too_many_arguments)]
pub fn descend<M, const D: usize, F>(
    model: M,
    optim: &mut burn::optim::ModuleOptimizer,
    class_weights: &[f32],
    lr: f64,
    x: &[f32],
    shape: [usize; D],
    labels: &[i64],
    shards: usize,
    forward: F,
) -> (M, f64, usize)
where
    M: Module + Clone + Send,
    F: Fn(&M, Tensor<D>) -> Tensor<2> + Sync,
{
    let (grads, loss, correct) = sharded_grads(&model, class_weights, x, shape, labels, shards, forward);
    (optim.step(lr, model, grads), loss, correct)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::loss::CrossEntropyLossConfig;
    use burn::nn::{BatchNorm, BatchNormConfig};
    use facepilot_model::linear::Linear;

    #[derive(Module, Debug)]
    struct Normed {
        bn: BatchNorm,
    }

    /// After a sharded step the running mean is the mean of the shards' updates, each from the
    /// value before the step: the same on every run, whichever thread reaches its BatchNorm
    /// first, and readable at once (no update left pending on a thread).
    #[test]
    fn running_statistics_are_the_mean_of_the_shards_updates_after_each_step() {
        let device = cpu().autodiff();
        let model = Normed { bn: BatchNormConfig::new(3).init(&device) };
        let (rows, momentum) = (8, 0.1);
        let mut expected = [0f64; 3];
        for step in 0..4 {
            let x: Vec<f32> = (0..rows * 3).map(|i| ((i * 13 + step * 7) % 17) as f32 / 3.0).collect();
            let labels = vec![0i64; rows];
            sharded_grads(&model, &[], &x, [rows, 3], &labels, 2, |m: &Normed, x: Tensor<2>| {
                let [r, c] = x.dims();
                m.bn.forward(x.reshape([r, c, 1])).reshape([r, c])
            });
            for (ch, e) in expected.iter_mut().enumerate() {
                let mean =
                    |lo: usize, hi: usize| (lo..hi).map(|r| f64::from(x[r * 3 + ch])).sum::<f64>() / (hi - lo) as f64;
                let update = |m: f64| (1.0 - momentum) * *e + momentum * m;
                *e = (update(mean(0, rows / 2)) + update(mean(rows / 2, rows))) / 2.0;
            }
            let got = values(model.bn.running_mean.value());
            for (ch, (g, e)) in got.iter().zip(expected).enumerate() {
                assert!((f64::from(*g) - e).abs() < 1e-5, "step {step}, channel {ch}: {g} against {e}");
            }
        }
    }

    /// The gradients of a batch split over threads are those of the whole batch, however it is
    /// split (a model without BatchNorm, whose shards see the same function), with class weights
    /// or without; without, they are burn's cross-entropy's.
    #[test]
    fn sharded_gradients_are_the_whole_batch_gradient_weighted_or_not() {
        let device = cpu().autodiff();
        let model = Linear::new(6, 4, true, &device);
        let rows = 7;
        let x: Vec<f32> = (0..rows * 6).map(|i| ((i * 37 % 11) as f32 - 5.0) / 4.0).collect();
        let labels: Vec<i64> = (0..rows as i64).map(|i| i % 4).collect();
        let grads = |weights: &[f32], shards| {
            let (g, loss, correct) =
                sharded_grads(&model, weights, &x, [rows, 6], &labels, shards, |m: &Linear, x| m.forward(x));
            let w: Tensor<2> = g.get(model.weight.id).expect("a weight gradient");
            let b: Tensor<1> = g.get(model.bias.as_ref().unwrap().id).expect("a bias gradient");
            (values(w), values(b), loss, correct)
        };
        // Unweighted, the loss is burn's cross-entropy (its mean over the rows).
        let plain = grads(&[], 1);
        let logits = model.forward(Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, 6]), &device));
        let targets = Tensor::<1, Int>::from_data(TensorData::new(labels.clone(), [rows]), &device);
        let burn_ce = CrossEntropyLossConfig::new().init(&device).forward(logits, targets);
        let burn_w: Tensor<2> = GradientsParams::from_grads(burn_ce.backward(), &model).get(model.weight.id).unwrap();
        for (a, b) in plain.0.iter().zip(values(burn_w)) {
            assert!((a - b).abs() < 1e-5, "ours {a} vs burn's {b}");
        }
        // Weights of 1 are no weights; a heavier class changes the gradient.
        let ones = grads(&[1.0; 4], 1);
        assert!(plain.0.iter().zip(&ones.0).all(|(a, b)| (a - b).abs() < 1e-6));
        let heavy: &[f32] = &[3.0, 1.0, 1.0, 1.0];
        let weighted = grads(heavy, 1);
        assert!(plain.0.iter().zip(&weighted.0).any(|(a, b)| (a - b).abs() > 1e-3), "class 0 weighs more");
        // The loss reported is the rows times the weighted mean.
        let out = values(model.forward(Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, 6]), &device)));
        let (l, w, _) = loss_and_correct(&out, 4, &labels, heavy);
        assert!((w - 11.0).abs() < 1e-9, "two rows of class 0 at 3, five at 1: {w}");
        assert!((weighted.2 - l * rows as f64 / w).abs() < 1e-4 && (weighted.2 - plain.2).abs() > 1e-3);
        for weights in [&[][..], heavy] {
            let whole = grads(weights, 1);
            assert!(whole.0.iter().any(|v| v.abs() > 1e-3), "a gradient to compare: {:?}", whole.0);
            for shards in [2, 3, 7, 20] {
                let split = grads(weights, shards);
                for (a, b) in whole.0.iter().chain(&whole.1).zip(split.0.iter().chain(&split.1)) {
                    assert!((a - b).abs() < 1e-5, "{shards} shards, weights {weights:?}: {a} vs {b}");
                }
                assert!((whole.2 - split.2).abs() < 1e-4 && whole.3 == split.3, "{shards} shards: loss, correct");
            }
        }
    }
}
