//! Re-measuring the network's BatchNorm statistics on other faces (AdaBN, Li et al. 2016): the
//! weights stay as trained; each BatchNorm's running mean and variance, which the network was
//! trained to expect from drawn faces, are measured again on a mix of real face crops and drawn
//! frames. Real photographs differ from ours most in what the first layers see (skin texture,
//! colour, contrast, noise), and those layers' statistics are what this moves.
//!
//! The mix keeps a share of drawn frames so that the statistics sit between the two domains
//! and the network still reads its own faces (`real_share` 1 would measure real faces alone).
//! burn's BatchNorm keeps an exponential average (momentum 0.1) of its batches' statistics;
//! after a warm-up of [`WARM_UP`] batches the snapshots of every later batch are averaged, so
//! the result is the mean over all of them, not over the last few.

use burn::module::Module;
use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::rng::Rng;
use facepilot_gestures::normalise_into;
use facepilot_model::infer::cpu;
use facepilot_model::weights::{TensorFile, collect};
use facepilot_model::{Gba, GbaConfig};

use crate::error::{Result, TrainError};

/// Batches before the snapshots start being averaged: by then the trained statistics weigh
/// 0.9²¹ ≈ 11 % in burn's running average, and about 1.4 % once averaged over the 80 snapshots
/// after it (the default 100 batches).
pub const WARM_UP: usize = 20;

/// How the statistics are measured.
#[derive(Debug, Clone, Copy)]
pub struct AdaptOptions {
    /// Batches run through the network (at least [`WARM_UP`] + 1).
    pub batches: usize,
    /// Frames a batch.
    pub batch: usize,
    /// The share of a batch's frames drawn from the real crops (0–1); the rest are drawn frames.
    pub real_share: f64,
    /// Seed of the frames' order.
    pub seed: u64,
}

impl Default for AdaptOptions {
    fn default() -> Self {
        Self { batches: 100, batch: 64, real_share: 0.3, seed: 0 }
    }
}

/// Frames to measure on: RGB crops `size × size`, in groups (one a face or a recording), each
/// group drawn as often as the others so that a long recording does not outweigh a photograph.
#[derive(Debug, Clone, Default)]
pub struct FramePool {
    /// The groups' frames.
    pub groups: Vec<Vec<Vec<u8>>>,
}

impl FramePool {
    /// Frames in all groups.
    pub fn len(&self) -> usize {
        self.groups.iter().map(Vec::len).sum()
    }

    /// Whether no group has a frame.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn draw<'a>(&'a self, rng: &mut Rng) -> &'a [u8] {
        let full = || self.groups.iter().filter(|g| !g.is_empty());
        let g = full().nth(rng.below(full().count())).expect("a group with frames");
        &g[rng.below(g.len())]
    }
}

/// `net` (of `config`) with its BatchNorm statistics measured on `real` and `drawn` frames mixed
/// as `o` says; every other tensor is left as it was. `progress` gets (batches done, batches).
pub fn adapt_batchnorm(
    net: &Gba,
    config: &GbaConfig,
    real: &FramePool,
    drawn: &FramePool,
    o: &AdaptOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Gba> {
    let size = config.image_size;
    if !(0.0..=1.0).contains(&o.real_share) {
        return Err(TrainError::Options(format!("real share {}: not within 0–1", o.real_share)));
    }
    if o.batches <= WARM_UP || o.batch < 2 {
        return Err(TrainError::Options(format!(
            "{} batches of {}: need more than {WARM_UP} batches of 2 frames or more",
            o.batches, o.batch
        )));
    }
    if o.real_share > 0.0 && real.is_empty() {
        return Err(TrainError::Data("no real face frames to measure on".into()));
    }
    if o.real_share < 1.0 && drawn.is_empty() {
        return Err(TrainError::Data("no drawn frames to mix in".into()));
    }
    if let Some(f) = real.groups.iter().chain(&drawn.groups).flatten().find(|f| f.len() != size * size * 3) {
        return Err(TrainError::Data(format!("a frame of {} bytes: not {size} × {size} RGB", f.len())));
    }
    let device = cpu().autodiff();
    let model = Gba::from_tensors(config, collect(&mut net.clone(), ""), &device)?.train();
    let mut rng = Rng::new(o.seed);
    let per = 3 * size * size;
    let mut mean: Option<TensorFile> = None;
    for i in 0..o.batches {
        let mut x = vec![0f32; o.batch * per];
        for dst in x.chunks_exact_mut(per) {
            let pool = if f64::from(rng.unit()) < o.real_share { real } else { drawn };
            normalise_into(pool.draw(&mut rng), size, dst);
        }
        // A forward pass in training mode is what updates the running statistics.
        let _ = model.frame_features(Tensor::<4>::from_data(TensorData::new(x, [o.batch, 3, size, size]), &device));
        if i >= WARM_UP {
            let now = collect(&mut model.valid(), "");
            let seen = (i - WARM_UP) as f64;
            mean = Some(match mean {
                None => now,
                Some(m) => TensorFile::weighted_mean(&[(&m, seen), (&now, 1.0)]).map_err(TrainError::Options)?,
            });
        }
        progress(i + 1, o.batches);
    }
    let mean = mean.ok_or_else(|| TrainError::Options("no batch after the warm-up".into()))?;
    Ok(Gba::from_tensors(config, mean, &cpu())?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use facepilot_model::weights::StoredTensor;

    fn small() -> (GbaConfig, Gba) {
        let config = GbaConfig { width: 0.5, image_size: 32, frames: 2, ..GbaConfig::new() };
        let net = Gba::new(&config, &cpu()).unwrap();
        (config, net)
    }

    fn frames(n: usize, size: usize, seed: u64) -> Vec<Vec<u8>> {
        let mut r = Rng::new(seed);
        (0..n).map(|_| (0..size * size * 3).map(|_| r.below(256) as u8).collect()).collect()
    }

    fn floats(f: &TensorFile, name: &str) -> Vec<f32> {
        match &f.tensors[name] {
            StoredTensor::Float { values, .. } => values.clone(),
            StoredTensor::Int { .. } => panic!("{name} is not a float tensor"),
        }
    }

    /// Only BatchNorm's running statistics move; they move for every BatchNorm; the same seed
    /// gives the same statistics, another frame set others.
    #[test]
    fn only_the_running_statistics_move_and_the_same_seed_gives_the_same() {
        let (config, net) = small();
        let s = config.image_size;
        let real = FramePool { groups: vec![frames(6, s, 1), frames(3, s, 2)] };
        let drawn = FramePool { groups: vec![frames(8, s, 3)] };
        let o = AdaptOptions { batches: WARM_UP + 4, batch: 4, real_share: 0.5, seed: 7 };
        let before = collect(&mut net.clone(), "");
        let a = collect(&mut adapt_batchnorm(&net, &config, &real, &drawn, &o, &mut |_, _| {}).unwrap(), "");
        let again = collect(&mut adapt_batchnorm(&net, &config, &real, &drawn, &o, &mut |_, _| {}).unwrap(), "");
        let other_real = FramePool { groups: vec![frames(6, s, 9)] };
        let b = collect(&mut adapt_batchnorm(&net, &config, &other_real, &drawn, &o, &mut |_, _| {}).unwrap(), "");
        let (mut stats, mut moved) = (0, 0);
        for name in before.tensors.keys() {
            if let StoredTensor::Int { .. } = before.tensors[name] {
                continue;
            }
            let (x, y) = (floats(&before, name), floats(&a, name));
            if name.contains("running_") {
                stats += 1;
                moved += usize::from(x != y);
                assert_eq!(y, floats(&again, name), "{name}: another result from the same seed");
                assert_ne!(y, floats(&b, name), "{name}: the same from other frames");
            } else {
                assert_eq!(x, y, "{name} is not a statistic, yet it changed");
            }
        }
        assert!(stats > 20, "only {stats} running statistics");
        assert_eq!(moved, stats, "some BatchNorms kept the trained statistics");
    }

    /// What cannot be measured is refused by name.
    #[test]
    fn an_empty_pool_a_wrong_frame_or_a_bad_share_is_refused() {
        let (config, net) = small();
        let s = config.image_size;
        let drawn = FramePool { groups: vec![frames(4, s, 3)] };
        let some = FramePool { groups: vec![frames(2, s, 1)] };
        let o = AdaptOptions { batches: WARM_UP + 1, batch: 2, real_share: 0.5, seed: 0 };
        let err = |real: &FramePool, drawn: &FramePool, o: &AdaptOptions| {
            adapt_batchnorm(&net, &config, real, drawn, o, &mut |_, _| {}).expect_err("refused").to_string()
        };
        assert!(err(&FramePool::default(), &drawn, &o).contains("no real face frames"));
        assert!(err(&some, &FramePool::default(), &o).contains("no drawn frames"));
        let wrong = FramePool { groups: vec![frames(2, s + 1, 1)] };
        assert!(err(&wrong, &drawn, &o).contains("not 32 × 32 RGB"));
        assert!(err(&some, &drawn, &AdaptOptions { real_share: 1.5, ..o }).contains("not within 0–1"));
        assert!(err(&some, &drawn, &AdaptOptions { batches: WARM_UP, ..o }).contains("batches"));
        // A pool of drawn frames alone is fine with no real share, and real alone with all of it.
        let only = |real: &FramePool, drawn: &FramePool, share| {
            adapt_batchnorm(&net, &config, real, drawn, &AdaptOptions { real_share: share, ..o }, &mut |_, _| {})
        };
        assert!(only(&FramePool::default(), &drawn, 0.0).is_ok());
        assert!(only(&some, &FramePool::default(), 1.0).is_ok());
    }
}
