//! Frame pre-training: before the clip network trains, its per-frame path (GhostNet, spatial
//! attention, projection) learns to name the expression of single frames near each gesture's
//! apex, through a temporary linear head. With no ImageNet weights on these machines this
//! stands in for the paper's pre-trained backbone: from random weights the full clip network
//! sits at chance for many epochs, a frame classifier gets out of it within one or two.

use std::time::Instant;

use burn::module::Module;
use burn::optim::AdamConfig;
use facepilot_data::augment;
use facepilot_data::rng::Rng;
use facepilot_gestures::normalise_into;
use facepilot_model::Gba;
use facepilot_model::linear::Linear;
use rayon::prelude::*;

use crate::clips::ClipSet;
use crate::step::descend;

/// The network's frame path with a temporary classifier on top.
#[derive(Module, Debug)]
pub struct FrameClassifier {
    /// The GBA network (only its frame path is used here).
    pub net: Gba,
    /// Frame features → classes.
    pub head: Linear,
}

/// One pre-training epoch's figures.
#[derive(Debug, Clone, Copy)]
pub struct PretrainEpoch {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean loss.
    pub loss: f64,
    /// Frame accuracy.
    pub acc: f64,
    /// Seconds.
    pub seconds: f64,
}

/// A frame of clip `i` that shows its class: within a frame of the apex for a gesture, any
/// frame for `neutral` or a clip without timing.
fn pick_frame(set: &ClipSet, i: usize, neutral: Option<usize>, rng: &mut Rng) -> usize {
    let c = &set.clips[i];
    let n = c.frames.len();
    match c.apex {
        Some(a) if Some(c.label) != neutral => {
            ((a.round() as isize - 1 + rng.below(3) as isize).max(0) as usize).min(n - 1)
        }
        Some(_) => rng.below(n),
        None => n / 2,
    }
}

/// Trains `net`'s frame path for `epochs` epochs on frames of the clips `idx`; returns it.
#[allow(clippy::too_many_arguments)]
pub fn pretrain_frames(
    net: Gba,
    set: &ClipSet,
    idx: &[usize],
    epochs: usize,
    batch: usize,
    lr: f64,
    seed: u64,
    shards: usize,
    on_epoch: &mut dyn FnMut(PretrainEpoch),
) -> Gba {
    let device = net.proj.weight.val().device();
    let (_, p) = net.proj.dims();
    let k = set.classes.len();
    let mut model = FrameClassifier { net, head: Linear::new(p, k, true, &device) }.train();
    let mut optim = AdamConfig::new().init();
    let neutral = set.classes.iter().position(|c| c == "neutral");
    let s = set.size;
    let per = 3 * s * s;
    let mut order = idx.to_vec();
    for epoch in 1..=epochs {
        let t0 = Instant::now();
        let mut rng = Rng::derive(seed, 0xf4a3e, epoch as u64);
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut loss_sum, mut correct, mut seen) = (0.0, 0, 0);
        for chunk in order.chunks(batch) {
            let mut x = vec![0f32; chunk.len() * per];
            let y: Vec<i64> = x
                .par_chunks_exact_mut(per)
                .zip(chunk.par_iter())
                .enumerate()
                .map(|(j, (dst, &i))| {
                    let mut r = Rng::derive(seed ^ epoch as u64, i as u64, j as u64);
                    let f = pick_frame(set, i, neutral, &mut r);
                    normalise_into(&set.clips[i].frames[f], s, dst);
                    augment::apply_random(&mut r, dst, s, &set.classes, set.clips[i].label) as i64
                })
                .collect();
            let b = chunk.len();
            let (l, c);
            (model, l, c) =
                descend(model, &mut optim, &[], lr, &x, [b, 3, s, s], &y, shards, |m: &FrameClassifier, x| {
                    m.head.forward(m.net.frame_features(x))
                });
            loss_sum += l;
            correct += c;
            seen += b;
        }
        on_epoch(PretrainEpoch {
            epoch,
            loss: loss_sum / seen.max(1) as f64,
            acc: correct as f64 / seen.max(1) as f64,
            seconds: t0.elapsed().as_secs_f64(),
        });
    }
    model.net
}
