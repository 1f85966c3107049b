//! One training run: Adam on cross-entropy, a cosine learning-rate decay, early stopping on the
//! validation loss, best and last checkpoints, per-epoch metrics as CSV, resumable.
//!
//! Run folder: `best.safetensors`, `last.safetensors`, `config.json` (the network and its frame
//! sampling, what `predict`, `eval` and the stream reload), `metrics.csv`, `state.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::AdamConfig;
use facepilot_data::rng::Rng;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::{Readout, cpu};
use facepilot_model::weights::{TensorFile, collect};
use facepilot_model::{Gba, GbaConfig};
use serde::{Deserialize, Serialize};

use crate::clips::{ClipSet, Sampling};
use crate::error::{Result, TrainError, file_err};
use crate::metrics::{EpochRecord, write_metrics};
use crate::predict::predict_windows;
use crate::step::{Variation, descend, fill_batch, loss_and_correct};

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
    /// The run's network is the mean of the weights of its best epoch and of every epoch after
    /// it (those early stopping's patience ran), not the best epoch's alone: with a validation
    /// set of a few clips, which epoch scores best is partly chance, and the mean of the
    /// neighbouring epochs is a steadier point than any one of them. Epochs of this invocation only.
    #[serde(default)] // runs saved before the option existed kept the best epoch
    pub average_tail: bool,
    /// Share of training windows given blobs of colour around the face (`augment::backdrop`):
    /// clips from one room (an enrollment's) teach its background as part of each gesture.
    #[serde(default)] // runs saved before the option existed had none
    pub backdrop: f32,
    /// Share of training windows seen through another camera's colours, filter and noise
    /// (`augment::camera_look`): our faces are all drawn through one ideal camera.
    #[serde(default)] // runs saved before the option existed had none
    pub camera_look: f32,
    /// Share of training windows given a face of other proportions (`augment::reshape`): our
    /// drawn faces keep one layout of eyes, mouth and chin, real ones do not.
    #[serde(default)] // runs saved before the option existed had none
    pub reshape: f32,
    /// For a luma-and-mesh network: share of training windows whose luminance (channel 0) is
    /// brightened or darkened (`augment::luma_gain`), the mesh's lines left as drawn: a real
    /// face's light is not our drawn faces', and the reading must not turn on it.
    #[serde(default)] // runs saved before the option existed had none
    pub luma_gain: f32,
    /// A limit on this invocation's time, `None` for none: enrollment promises its user a
    /// model within minutes on whatever machine they have.
    #[serde(default)] // runs saved before the option existed had none
    pub time_budget: Option<TimeBudget>,
}

/// How long a run may take: an epoch starts only if, at the mean pace of the invocation's
/// epochs so far, it and `spare_epochs` more would end within `seconds` (the work that follows
/// the run, such as enrollment's last epoch on every repetition). The first epoch always runs;
/// the best epoch so far is kept, as when early stopping ends a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeBudget {
    /// Seconds from the first epoch's start.
    pub seconds: f64,
    /// Epochs' worth of time kept for what follows.
    pub spare_epochs: f64,
}

impl TimeBudget {
    /// Whether another epoch fits, `epochs` of them having taken `elapsed_s`.
    pub fn fits_another(&self, elapsed_s: f64, epochs: usize) -> bool {
        epochs == 0 || elapsed_s + elapsed_s / epochs as f64 * (1.0 + self.spare_epochs) <= self.seconds
    }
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
            average_tail: false,
            backdrop: 0.0,
            camera_look: 0.0,
            reshape: 0.0,
            luma_gain: 0.0,
            time_budget: None,
        }
    }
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
    /// Epochs whose weights `best` is the mean of (1: the best epoch's own; see `average_tail`).
    pub averaged_epochs: usize,
    /// Whether `time_budget` ended the run, before early stopping or the epoch limit did.
    pub out_of_time: bool,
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
#[derive(Debug, Clone)]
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
                input: config.input.clone(),
                soften_luma: config.soften_luma,
                partner: config.partner.clone(),
                partner_weight: config.partner_weight,
                partner_gain: config.partner_gain,
                exposure: config.exposure,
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
    // With `average_tail`: the weights of the best epoch and of those after it, once this
    // invocation has a best epoch of its own (a resumed run's earlier best is not among them).
    let mut tail: Option<Vec<TensorFile>> = None;

    let (mut epochs_run, mut out_of_time) = (0usize, false);
    while state.epochs_done < opts.epochs && state.bad_epochs < opts.patience.max(1) {
        if opts.time_budget.is_some_and(|b| !b.fits_another(started.elapsed().as_secs_f64(), epochs_run)) {
            out_of_time = true;
            break;
        }
        epochs_run += 1;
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
                Variation {
                    augment: opts.augment,
                    idle_windows: opts.idle_windows,
                    backdrop: opts.backdrop,
                    camera_look: opts.camera_look,
                    reshape: opts.reshape,
                    luma_gain: opts.luma_gain,
                },
                opts.seed ^ ((epoch as u64) << 32 | step as u64),
                true,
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
            tail = opts.average_tail.then(Vec::new);
        } else {
            state.bad_epochs += 1;
        }
        if let Some(t) = tail.as_mut() {
            t.push(collect(&mut snapshot.clone(), ""));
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
    // The best epoch's weights and those after it, averaged.
    let tail = tail.unwrap_or_default();
    let averaged_epochs = tail.len().max(1);
    if tail.len() > 1 {
        let mean =
            TensorFile::mean(&tail).map_err(|e| TrainError::Options(format!("averaging the last epochs: {e}")))?;
        best = Gba::from_tensors(config, mean, &cpu())?;
        best.save(config, &files.best())?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let clips_per_s = clips_seen as f64 / seconds.max(1e-9);
    Ok(RunOutcome { state, best, seconds, clips_per_s, averaged_epochs, out_of_time })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_epoch_starts_only_if_it_and_the_spare_ones_fit_the_budget_at_the_pace_so_far() {
        let b = TimeBudget { seconds: 180.0, spare_epochs: 1.0 };
        assert!(b.fits_another(0.0, 0) && b.fits_another(500.0, 0), "the first epoch always runs");
        // 16 s an epoch: after 8 (128 s) two more end at 160 s; after 9 (144 s) at 176 s; after 10 (160 s) past it.
        assert!(b.fits_another(128.0, 8));
        assert!(b.fits_another(144.0, 9));
        assert!(!b.fits_another(160.0, 10));
        assert!(!TimeBudget { spare_epochs: 0.0, ..b }.fits_another(170.0, 10));
        assert!(TimeBudget { spare_epochs: 0.0, ..b }.fits_another(162.0, 10));
    }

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
}
