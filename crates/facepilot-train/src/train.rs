//! One training run: Adam on cross-entropy, a cosine learning-rate decay, early stopping on the
//! validation loss, best and last checkpoints, per-epoch metrics as CSV, resumable.
//!
//! Run folder: `best.safetensors`, `last.safetensors`, `config.json` (the network and its frame
//! sampling, what `predict`, `eval` and the stream reload), `metrics.csv`, `state.json`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::augment::Augment;
use facepilot_data::rng::Rng;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::{Readout, argmax, cpu, values};
use facepilot_model::{Gba, GbaConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::clips::{ClipSet, Sampling};
use crate::error::{Result, TrainError, file_err};

/// Options of a training run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Most epochs.
    pub epochs: usize,
    /// Epochs without a better validation loss before stopping.
    pub patience: usize,
    /// Clips per step.
    pub batch: usize,
    /// Peak learning rate (cosine decay to a twentieth of it over `epochs`).
    pub lr: f64,
    /// Seed of the window sampling and augmentation.
    pub seed: u64,
    /// Augment training clips.
    pub augment: bool,
    /// Steps per epoch; 0 = one pass over the training clips.
    pub steps_per_epoch: usize,
    /// Epochs of frame pre-training before the clip epochs (fresh starts only).
    #[serde(default)]
    pub pretrain_epochs: usize,
    /// Share of a gesture clip's training windows taken where the gesture is not under way
    /// (before its onset or after its end) and labelled `neutral`, when the clip has room.
    #[serde(default)] // runs saved before the option existed
    pub idle_windows: f32,
    /// Parts each batch is split into, their passes on threads of their own ([`sharded_grads`]).
    #[serde(default = "one_shard")] // runs saved before the option existed had one
    pub shards: usize,
    /// Weight of `neutral` windows in the clip epochs' cross-entropy, the others' being 1: above 1,
    /// a gesture taken for neutral costs less than neutral taken for a gesture, as it does live (a
    /// missed gesture is made again; a command nobody asked for moves the robot). The losses,
    /// training and validation, are the weighted means.
    #[serde(default = "unit_weight")] // runs saved before the option existed weighted all alike
    pub neutral_weight: f32,
}

fn unit_weight() -> f32 {
    1.0
}

fn one_shard() -> usize {
    1
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 60,
            patience: 8,
            batch: 8,
            lr: 2e-3,
            seed: 0,
            augment: true,
            steps_per_epoch: 0,
            pretrain_epochs: 0,
            idle_windows: 0.0,
            shards: 2,
            neutral_weight: 1.0,
        }
    }
}

/// One epoch's figures (a row of `metrics.csv`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochRecord {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Training accuracy (on augmented windows).
    pub train_acc: f64,
    /// Validation loss.
    pub val_loss: f64,
    /// Validation accuracy.
    pub val_acc: f64,
    /// Learning rate of the epoch.
    pub lr: f64,
    /// Wall time of the epoch, seconds.
    pub seconds: f64,
}

/// What a run reports while it goes.
#[derive(Debug, Clone)]
pub enum Progress {
    /// A frame pre-training epoch finished.
    Pretrain(crate::pretrain::PretrainEpoch),
    /// A step finished.
    Step {
        /// 1-based epoch.
        epoch: usize,
        /// 1-based step within the epoch.
        step: usize,
        /// Steps per epoch.
        steps: usize,
        /// Running mean training loss of the epoch.
        loss: f64,
        /// Training clips per second so far this epoch.
        clips_per_s: f64,
    },
    /// A resumed run goes on: where it stood.
    Resumed {
        /// Epochs already done.
        epochs_done: usize,
        /// The epoch of the best validation loss so far.
        best_epoch: usize,
        /// Epochs since that one, which count towards `patience`.
        bad_epochs: usize,
        /// The run's `patience` now.
        patience: usize,
    },
    /// An epoch finished (validation included).
    Epoch {
        /// Its figures.
        record: EpochRecord,
        /// Whether it is the best so far (checkpoint written).
        best: bool,
    },
}

/// Where a run stands; `state.json`, so `--resume` can go on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunState {
    /// Epochs done.
    pub epochs_done: usize,
    /// Best validation loss so far.
    pub best_val_loss: f64,
    /// Its epoch.
    pub best_epoch: usize,
    /// Epochs since it.
    pub bad_epochs: usize,
    /// Every epoch's record.
    pub history: Vec<EpochRecord>,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// The options the run was started with.
    pub options: TrainOptions,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// Final state.
    pub state: RunState,
    /// The best network (validation mode).
    pub best: Gba,
    /// Seconds spent training (this invocation).
    pub seconds: f64,
    /// Training clips per second (this invocation).
    pub clips_per_s: f64,
}

/// The run folder's files.
pub struct RunFiles {
    /// Folder.
    pub dir: PathBuf,
}

impl RunFiles {
    /// `dir/best.safetensors`.
    pub fn best(&self) -> PathBuf {
        self.dir.join("best.safetensors")
    }
    /// `dir/last.safetensors`.
    pub fn last(&self) -> PathBuf {
        self.dir.join("last.safetensors")
    }
    /// `dir/metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.dir.join("metrics.csv")
    }
    /// `dir/state.json`.
    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }
}

/// Writes the normalised, augmented windows of `idx` and their labels.
pub fn fill_batch(
    set: &ClipSet,
    sampling: Sampling,
    idx: &[usize],
    augment: bool,
    rng_seed: u64,
    train: bool,
    idle_windows: f32,
) -> (Vec<f32>, Vec<i64>) {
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
            let label = if augment { Augment::random(&mut rng).apply(dst, s, label) } else { label };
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
/// does without SyncBatchNorm); its running statistics are averaged over the shards.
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
    let mut acc = burn::optim::GradientsAccumulator::<M>::new();
    let (mut loss, mut correct) = (0.0, 0);
    for (g, l, c) in parts {
        acc.accumulate(model, g);
        loss += l;
        correct += c;
    }
    (acc.grads(), loss * rows as f64 / (total_weight as f64).max(f64::MIN_POSITIVE), correct)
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
    let device = cpu();
    let s = set.size;
    let shape = |n: usize| [n, sampling.frames, 3, s, s];
    let mut out = Vec::new();
    for chunk in idx.chunks(batch.max(1)) {
        let (mut x, _) = fill_batch(set, sampling, chunk, false, 0, false, 0.0);
        let mut logits =
            values(net.forward(Tensor::from_data(TensorData::new(x.clone(), shape(chunk.len())), &device)));
        for view in &readout.views {
            // The extra views' windows end a frame earlier, as the stream has them (see its docs).
            let per = sampling.frames * 3 * s * s;
            x.par_chunks_exact_mut(per).zip(chunk.par_iter()).for_each(|(dst, &i)| {
                let clip = &set.clips[i];
                sampling.fill(clip, s, sampling.eval_start(clip).saturating_sub(1), dst);
                view.apply(dst, s);
            });
            let v = values(net.forward(Tensor::from_data(TensorData::new(x.clone(), shape(chunk.len())), &device)));
            readout.add(&mut logits, view, &v);
        }
        readout.finish(&mut logits);
        out.extend(logits);
    }
    out
}

/// The validation loss (weighted as in training) and accuracy.
fn validate(net: &Gba, set: &ClipSet, sampling: Sampling, idx: &[usize], k: usize, weights: &[f32]) -> (f64, f64) {
    if idx.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let fast = FastGba::new(net);
    let logits = predict_windows(&fast, set, sampling, idx, 16, &Readout::default());
    let labels: Vec<i64> = idx.iter().map(|&i| set.clips[i].label as i64).collect();
    let (loss, weight, correct) = loss_and_correct(&logits, k, &labels, weights);
    (loss / weight, correct as f64 / idx.len() as f64)
}

fn write_metrics(path: &Path, history: &[EpochRecord]) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(file_err(path))?);
    writeln!(f, "epoch,train_loss,train_acc,val_loss,val_acc,lr,seconds").map_err(file_err(path))?;
    for r in history {
        writeln!(
            f,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6e},{:.2}",
            r.epoch, r.train_loss, r.train_acc, r.val_loss, r.val_acc, r.lr, r.seconds
        )
        .map_err(file_err(path))?;
    }
    f.flush().map_err(file_err(path))
}

/// Reads a run's `metrics.csv` (for the curves of `eval`).
pub fn read_metrics(path: &Path) -> Result<Vec<EpochRecord>> {
    let text = std::fs::read_to_string(path).map_err(file_err(path))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| TrainError::File { path: path.to_path_buf(), message: format!("line {}: {e}", i + 1) })?;
        if v.len() != 7 {
            return Err(TrainError::File {
                path: path.to_path_buf(),
                message: format!("line {}: expected 7 columns, got {}", i + 1, v.len()),
            });
        }
        out.push(EpochRecord {
            epoch: v[0] as usize,
            train_loss: v[1],
            train_acc: v[2],
            val_loss: v[3],
            val_acc: v[4],
            lr: v[5],
            seconds: v[6],
        });
    }
    Ok(out)
}

fn cosine_lr(opts: &TrainOptions, epoch: usize) -> f64 {
    let lo = opts.lr / 20.0;
    let x = (epoch.saturating_sub(1)) as f64 / opts.epochs.max(1) as f64;
    lo + 0.5 * (opts.lr - lo) * (1.0 + (std::f64::consts::PI * x).cos())
}

/// The state of a run that has done no epoch yet.
fn fresh_state(opts: &TrainOptions) -> RunState {
    RunState {
        epochs_done: 0,
        best_val_loss: f64::INFINITY,
        best_epoch: 0,
        bad_epochs: 0,
        history: Vec::new(),
        stopped_early: false,
        options: opts.clone(),
    }
}

/// The network a run starts from.
pub enum Init {
    /// PyTorch's default initialisation (seeded by burn).
    Fresh,
    /// A bare timm GhostNet backbone file.
    Backbone(PathBuf),
    /// Go on from the run folder's `last.safetensors` and `state.json`.
    Resume,
    /// Fine-tune a trained model (its `model.safetensors` or any checkpoint): its weights, a new
    /// run (epochs, early stopping and the learning rate's schedule start again), no pre-training.
    Model(PathBuf),
}

/// The clips of a run: training clips of one set, validation clips of another (or the same).
#[derive(Clone, Copy)]
pub struct RunData<'a> {
    /// Where the training clips are.
    pub set: &'a ClipSet,
    /// Indices of the training clips in `set`.
    pub train: &'a [usize],
    /// Where the validation clips are.
    pub val_set: &'a ClipSet,
    /// Indices of the validation clips in `val_set`.
    pub val: &'a [usize],
}

/// The clip epochs' class weights: `neutral` weighted `neutral_weight` times the rest (empty when
/// all are alike).
fn class_weights(classes: &[String], neutral_weight: f32) -> Result<Vec<f32>> {
    if !(neutral_weight.is_finite() && neutral_weight > 0.0) {
        return Err(TrainError::Options(format!("--neutral-weight must be above 0, not {neutral_weight}")));
    }
    if neutral_weight == 1.0 {
        return Ok(Vec::new());
    }
    let Some(n) = classes.iter().position(|c| c == "neutral") else {
        return Err(TrainError::Options("--neutral-weight needs a neutral class among the classes".into()));
    };
    let mut w = vec![1.0; classes.len()];
    w[n] = neutral_weight;
    Ok(w)
}

/// Trains `config` on `data.train`, validating on `data.val` after every epoch.
pub fn train_run(
    data: RunData,
    config: &GbaConfig,
    opts: &TrainOptions,
    dir: &Path,
    init: Init,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunOutcome> {
    let RunData { set, train, val_set, val } = data;
    if train.is_empty() {
        return Err(TrainError::Data("no training clips".into()));
    }
    if set.size != config.image_size || val_set.size != config.image_size {
        return Err(TrainError::Options(format!("clips are {}² but the model takes {}²", set.size, config.image_size)));
    }
    if opts.batch == 0 || opts.epochs == 0 {
        return Err(TrainError::Options("--batch and --epochs must be at least 1".into()));
    }
    std::fs::create_dir_all(dir).map_err(file_err(dir))?;
    let files = RunFiles { dir: dir.to_path_buf() };
    let device = cpu().autodiff();
    // The initial weights come from burn's generator: seed it, so a run is repeatable.
    device.seed(opts.seed);
    let sampling = Sampling { frames: config.frames, stride: config.frame_stride };
    let k = config.num_classes;

    let (mut model, mut state) = match init {
        Init::Resume => {
            let sp = files.state();
            let text = std::fs::read_to_string(&sp).map_err(file_err(&sp))?;
            let state: RunState = serde_json::from_str(&text).map_err(file_err(&sp))?;
            let (cfg, net) = Gba::load(&files.last(), &device)?;
            if &cfg != config {
                return Err(TrainError::Options(format!(
                    "{}: the run was trained with another config ({cfg:?})",
                    files.last().display()
                )));
            }
            // A run with nothing left to do is a mistake in the command, not a run of no epochs.
            if state.epochs_done >= opts.epochs {
                return Err(TrainError::Options(format!(
                    "{}: the run has done {} epochs already; --epochs {} asks for none more (raise it to go on)",
                    dir.display(),
                    state.epochs_done,
                    opts.epochs
                )));
            }
            if state.bad_epochs >= opts.patience.max(1) {
                return Err(TrainError::Options(format!(
                    "{}: its last {} epochs did not beat epoch {}'s validation loss, and --patience {} allows \
                     no more: raise --patience above {} to go on",
                    dir.display(),
                    state.bad_epochs,
                    state.best_epoch,
                    opts.patience,
                    state.bad_epochs
                )));
            }
            progress(Progress::Resumed {
                epochs_done: state.epochs_done,
                best_epoch: state.best_epoch,
                bad_epochs: state.bad_epochs,
                patience: opts.patience.max(1),
            });
            (net.train(), state)
        }
        Init::Model(p) => {
            let (cfg, net) = Gba::load(&p, &device)?;
            // The inference switches are not the network: a model whose config sets them still fits.
            let switches = GbaConfig {
                flip_average: config.flip_average,
                zoom_view: config.zoom_view,
                neutral_bias: config.neutral_bias,
                ..cfg.clone()
            };
            if switches != *config {
                return Err(TrainError::Options(format!(
                    "{}: the model is not the network these options ask for ({cfg:?}); give the options it was \
                     trained with (--width, --size, --frames, --stride, --classes)",
                    p.display()
                )));
            }
            (net.train(), fresh_state(opts))
        }
        other => {
            let mut net = Gba::new(config, &device)?;
            if let Init::Backbone(p) = other {
                net.load_backbone(&p, &device)?;
            }
            if opts.pretrain_epochs > 0 {
                let frames_batch = opts.batch * config.frames;
                net = crate::pretrain::pretrain_frames(
                    net,
                    set,
                    train,
                    opts.pretrain_epochs,
                    frames_batch,
                    // Single frames tolerate (and need) a bolder step than the clip network.
                    opts.lr * 2.0,
                    opts.seed,
                    opts.shards,
                    &mut |e| progress(Progress::Pretrain(e)),
                );
            }
            (net.train(), fresh_state(opts))
        }
    };
    let mut best = model.valid();
    if state.best_epoch > 0 && files.best().is_file() {
        best = Gba::load(&files.best(), &cpu())?.1;
    }

    let weights = class_weights(&set.classes, opts.neutral_weight)?;
    // A resumed run whose loss now weighs neutral otherwise measured its best with another
    // yardstick: measure that checkpoint again with this one, so early stopping compares like
    // with like.
    if state.best_epoch > 0 && state.options.neutral_weight != opts.neutral_weight && !val.is_empty() {
        state.best_val_loss = validate(&best, val_set, sampling, val, k, &weights).0;
        state.options.neutral_weight = opts.neutral_weight;
    }
    let mut optim = AdamConfig::new().init();
    let steps = if opts.steps_per_epoch > 0 { opts.steps_per_epoch } else { train.len().div_ceil(opts.batch) };
    let started = Instant::now();
    let mut clips_seen = 0usize;
    let mut order: Vec<usize> = train.to_vec();
    let s = set.size;

    while state.epochs_done < opts.epochs && state.bad_epochs < opts.patience.max(1) {
        let epoch = state.epochs_done + 1;
        let lr = cosine_lr(opts, epoch);
        let t0 = Instant::now();
        let mut rng = Rng::derive(opts.seed, 0x7a11, epoch as u64);
        // Fisher–Yates.
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut loss_sum, mut correct, mut seen) = (0.0, 0usize, 0usize);
        for step in 0..steps {
            let idx: Vec<usize> = (0..opts.batch).map(|j| order[(step * opts.batch + j) % order.len()]).collect();
            let (x, y) = fill_batch(
                set,
                sampling,
                &idx,
                opts.augment,
                opts.seed ^ ((epoch as u64) << 32 | step as u64),
                true,
                opts.idle_windows,
            );
            let b = idx.len();
            let shape = [b, sampling.frames, 3, s, s];
            let (l, c);
            (model, l, c) =
                descend(model, &mut optim, &weights, lr, &x, shape, &y, opts.shards, |m: &Gba, x| m.forward(x));
            loss_sum += l;
            correct += c;
            seen += b;
            clips_seen += b;
            progress(Progress::Step {
                epoch,
                step: step + 1,
                steps,
                loss: loss_sum / seen as f64,
                clips_per_s: seen as f64 / t0.elapsed().as_secs_f64(),
            });
        }
        let snapshot = model.valid();
        let (val_loss, val_acc) = if val.is_empty() {
            (loss_sum / seen as f64, f64::NAN)
        } else {
            validate(&snapshot, val_set, sampling, val, k, &weights)
        };
        let record = EpochRecord {
            epoch,
            train_loss: loss_sum / seen as f64,
            train_acc: correct as f64 / seen as f64,
            val_loss,
            val_acc,
            lr,
            seconds: t0.elapsed().as_secs_f64(),
        };
        let improved = val_loss < state.best_val_loss - 1e-4;
        if improved {
            state.best_val_loss = val_loss;
            state.best_epoch = epoch;
            state.bad_epochs = 0;
            snapshot.save(config, &files.best())?;
            best = snapshot.clone();
        } else {
            state.bad_epochs += 1;
        }
        snapshot.save(config, &files.last())?;
        state.epochs_done = epoch;
        state.history.push(record.clone());
        state.stopped_early = state.bad_epochs >= opts.patience.max(1) && epoch < opts.epochs;
        write_metrics(&files.metrics(), &state.history)?;
        let sp = files.state();
        std::fs::write(&sp, serde_json::to_string_pretty(&state).unwrap_or_default()).map_err(file_err(&sp))?;
        progress(Progress::Epoch { record, best: improved });
    }
    let seconds = started.elapsed().as_secs_f64();
    Ok(RunOutcome { state, best, seconds, clips_per_s: clips_seen as f64 / seconds.max(1e-9) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::loss::CrossEntropyLossConfig;
    use facepilot_model::linear::Linear;

    #[test]
    fn the_neutral_weight_needs_a_neutral_class_and_a_positive_value() {
        let classes: Vec<String> = ["smile", "neutral", "wink"].map(String::from).to_vec();
        assert_eq!(class_weights(&classes, 2.5).unwrap(), vec![1.0, 2.5, 1.0]);
        assert!(class_weights(&classes, 1.0).unwrap().is_empty());
        for bad in [0.0, -1.0, f32::NAN] {
            let e = class_weights(&classes, bad).unwrap_err().to_string();
            assert!(e.contains("--neutral-weight must be above 0"), "{e}");
        }
        let e = class_weights(&classes[..1], 2.0).unwrap_err().to_string();
        assert!(e.contains("needs a neutral class"), "{e}");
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
