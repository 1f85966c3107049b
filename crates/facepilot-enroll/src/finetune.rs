//! The personal model: the shipped network fine-tuned on a session's clips (strong
//! augmentation, synthetic replay of every class, early stopping on the held-out repetitions),
//! written as a model folder like `models/default` with a report on the held-out repetitions and
//! a profile whose thresholds were calibrated on the user's own rest.

use std::path::{Path, PathBuf};
use std::time::Instant;

use facepilot_model::engine::FastGba;
use facepilot_model::{Gba, GbaConfig};
use facepilot_protocol::bindings::Profile;
use facepilot_train::eval::Evaluation;
use facepilot_train::{
    Clip, ClipSet, Init, Progress, RunData, Sampling, TimeBudget, TrainOptions, predict_windows, train_run,
};
use facepilot_vision::labels::{Labels, Span};
use facepilot_vision::stream::StreamingRecognizer;
use serde::Serialize;

use crate::cut::{Cut, ROLL, STRETCHES, cut};
use crate::replay::replay_clips;

/// Steps an epoch takes at least (a short session's clips make only a few batches).
pub const MIN_STEPS: usize = 8;
/// The last epoch, on every repetition, at this share of the peak learning rate.
pub const LAST_EPOCH_LR: f64 = 0.5;
/// Clips per step.
const BATCH: usize = 16;

/// Steps of an epoch over `clips` training clips.
fn steps_per_epoch(clips: usize) -> usize {
    clips.div_ceil(BATCH).max(MIN_STEPS)
}

/// How the personal model is trained.
#[derive(Debug, Clone)]
pub struct EnrollOptions {
    /// Most epochs (early stopping usually ends sooner).
    pub epochs: usize,
    /// Epochs without a better held-out loss before stopping.
    pub patience: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Synthetic subjects whose clips of every class are replayed in training.
    pub replay_subjects: usize,
    /// Times each personal gesture clip is repeated in an epoch (they are few).
    pub gesture_repeat: usize,
    /// Seed of replay, sampling and augmentation.
    pub seed: u64,
    /// Custom classes the base model does not know, added after its own (the labels teach them).
    pub new_classes: Vec<String>,
    /// Train on time-stretched copies of each gesture clip too ([`crate::cut::STRETCHES`]): each
    /// takes one of the clip's `gesture_repeat` places in an epoch.
    pub stretch: bool,
    /// Roll two of each gesture's stretched copies by ±[`ROLL`] (not `head_tilt`'s): the
    /// gesture with the head rolled, which an upright session does not show.
    pub roll: bool,
    /// The fine-tuned weights are the mean of the best epoch's and the later ones'
    /// (`TrainOptions::average_tail`), before the last epoch on every repetition.
    pub average_tail: bool,
    /// Share of training windows given blobs of colour around the face
    /// (`TrainOptions::backdrop`): the session shows one room's background only.
    pub backdrop: f32,
    /// Share of the starting model's weights in the personal model's, the fine-tuned ones' being
    /// the rest (weight-space ensembling: Wortsman et al., "Robust fine-tuning of zero-shot
    /// models", 2022): fine-tuned on one session in one room, a model may read other rooms less
    /// safely than the one it started from.
    pub base_mix: f32,
    /// Seconds the training may take (0: no limit): no epoch starts that would leave too little
    /// of them for the last epoch on every repetition ([`facepilot_train::TimeBudget`]).
    pub time_budget_s: f64,
}

/// Epochs' worth of a training's time kept for what follows its early-stopped run: the last
/// epoch on every repetition (a tenth more clips than an epoch, no validation), the report and
/// the profile's calibration.
const SPARE_EPOCHS: f64 = 1.5;

impl Default for EnrollOptions {
    fn default() -> Self {
        Self {
            epochs: 10,
            patience: 3,
            lr: 3e-4,
            replay_subjects: 6,
            gesture_repeat: 6,
            seed: 0,
            new_classes: Vec::new(),
            stretch: true,
            // On: the 2.4 s real enrollment read 29-30 of 33 gesture spans on the shared video's
            // camera copies with it, 23-24 without (docs/enroll.md).
            roll: true,
            // Off: on 82011 it saved puffs, on 90302 its rest fired 43 puffs in 600 s (0 without).
            average_tail: false,
            backdrop: 0.5,
            // Off: half took 90302's rest in another room from 7 puffs in 600 s to 0, but the
            // real face's 2.4 s enrollment from 31 of 33 spans to 12 (docs/enroll.md).
            base_mix: 0.0,
            // The promise is 3 minutes on 2 cores; 10 s of it for the unforeseen.
            time_budget_s: 170.0,
        }
    }
}

/// Why a personal model could not be made.
#[derive(Debug, thiserror::Error)]
pub enum EnrollError {
    /// The session's clips.
    #[error(transparent)]
    Cut(#[from] crate::cut::CutError),
    /// Loading the base model.
    #[error(transparent)]
    Model(#[from] facepilot_model::ModelError),
    /// Training.
    #[error(transparent)]
    Train(#[from] facepilot_train::TrainError),
    /// A file of the model folder.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Something the session lacks.
    #[error("{0}")]
    Session(String),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> EnrollError + '_ {
    move |e| EnrollError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// What an enrollment produced, for people (`enroll.json` in the model folder).
#[derive(Debug, Clone, Serialize)]
pub struct EnrollReport {
    /// Personal clips per class (training + held out).
    pub personal_clips: std::collections::BTreeMap<String, usize>,
    /// Where each repetition's clip is centred in the session (s): the apex found in its span.
    pub apexes_s: std::collections::BTreeMap<String, f64>,
    /// Held-out personal clips.
    pub held_out: usize,
    /// Synthetic replay clips.
    pub replay_clips: usize,
    /// Held-out accuracy of the model it started from.
    pub base_accuracy: f64,
    /// Held-out accuracy of the personal model.
    pub accuracy: f64,
    /// Its epochs, and the best one.
    pub epochs: usize,
    /// The best epoch (its weights were kept, or averaged with the later ones').
    pub best_epoch: usize,
    /// Epochs whose weights were averaged, the best one and those after it (1: none).
    pub averaged_epochs: usize,
    /// Whether one more epoch then trained on every repetition, the held-out ones too (when a
    /// gesture was held out): the report is on the best epoch's weights (averaged), before it.
    pub last_epoch_on_every_repetition: bool,
    /// Share of the starting model's weights mixed into the personal model's
    /// ([`EnrollOptions::base_mix`]; 0: the fine-tuned weights alone).
    pub base_mix: f32,
    /// Seconds spent training.
    pub train_seconds: f64,
    /// Whether the time budget ended the training run before early stopping or its epoch limit did.
    pub stopped_by_time_budget: bool,
    /// What calibration on the user's rest set in the profile.
    pub calibration: Vec<String>,
}

/// The personal model from a session: `crops` (per frame, 30 FPS, `None` without a face) and its
/// `labels`, fine-tuned from the model folder `base`, written to `out` as a model folder.
/// `profile` is the profile whose bindings the personal one keeps (its thresholds are
/// calibrated anew). `progress` hears the training's steps and epochs.
#[allow(clippy::too_many_arguments)]
pub fn enroll_model(
    crops: &[Option<Vec<u8>>],
    size: usize,
    labels: &Labels,
    base: &Path,
    profile: &Profile,
    out: &Path,
    opts: &EnrollOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<EnrollReport, EnrollError> {
    let run_dir = out.join("run");
    std::fs::create_dir_all(&run_dir).map_err(io(&run_dir))?;
    let (base_config, base_net) = facepilot_model::folder::load(base)?;
    // The personal model reads its user's own face alone: a partner (what guards an unseen
    // real face, GbaConfig::partner) was not tuned with it and stays behind.
    let base_config = base_config.without_partner();
    if size != base_config.image_size {
        return Err(EnrollError::Session(format!("crops are {size}² but the model takes {}²", base_config.image_size)));
    }
    let mut classes = base_config.classes();
    classes.extend(opts.new_classes.iter().cloned());
    let stretches: &[f32] = if opts.stretch { &STRETCHES } else { &[] };
    let cuts = cut(crops, size, labels, &classes, &base_net, stretches, if opts.roll { ROLL } else { 0.0 })?;
    let sampling = Sampling { frames: base_config.frames, stride: base_config.frame_stride };
    // A custom class: the base network widened by a classifier row per new class, imprinted
    // from the class's own training clips.
    let widened = run_dir.join("base.safetensors");
    let (config, net) = if opts.new_classes.is_empty() {
        (base_config, base_net)
    } else {
        let k = base_config.num_classes;
        let rows: Vec<(Vec<f32>, f32)> = (0..opts.new_classes.len())
            .map(|j| {
                let mine: Vec<&Clip> = cuts
                    .iter()
                    .filter(|c| c.clip.label == k + j && !c.held_out && !c.stretched)
                    .map(|c| &c.clip)
                    .collect();
                imprint(&base_net, &mine, sampling, size).ok_or_else(|| {
                    EnrollError::Session(format!("no clip of the new class {:?} to learn it from", opts.new_classes[j]))
                })
            })
            .collect::<Result<_, _>>()?;
        facepilot_model::folder::with_new_classes(base, &opts.new_classes, Some(&rows), &widened)?;
        facepilot_model::folder::load(&widened)?
    };
    // It learns its user's crops as their camera gives them, so it reads them so too: the
    // exposure range (what brings an unseen face into our drawn faces' light) stays behind.
    let config = GbaConfig { exposure: None, ..config };
    let base = if opts.new_classes.is_empty() { base.to_path_buf() } else { widened.clone() };
    let mut personal_clips = std::collections::BTreeMap::new();
    for c in cuts.iter().filter(|c| !c.stretched) {
        *personal_clips.entry(classes[c.clip.label].clone()).or_insert(0) += 1;
    }
    let gestures = cuts.iter().filter(|c| c.rep.is_some() && !c.stretched).count();
    if gestures == 0 {
        return Err(EnrollError::Session("no gesture span with a face: nothing to enrol".into()));
    }
    let replay = replay_clips(&classes, opts.replay_subjects, size, opts.seed);
    let replay_n = replay.len();
    let mut set = ClipSet { classes: classes.clone(), size, clips: Vec::new(), skipped: Vec::new() };
    let (mut train, mut val) = (Vec::new(), Vec::new());
    // The held-out clips as training would take them, for the last epoch (below).
    let (mut held_out_train, mut gesture_held_out) = (Vec::new(), false);
    // A repetition's stretched copies take one of its places each; the clip as recorded the rest.
    let copies = stretches.len();
    let mut apexes_s = std::collections::BTreeMap::new();
    for Cut { clip, held_out, rep, stretched, apex_s } in cuts {
        if let (Some(at), false) = (apex_s, stretched) {
            apexes_s.insert(clip.clip_id.clone(), (at * 100.0).round() / 100.0);
        }
        let i = set.clips.len();
        set.clips.push(clip);
        let times = match (rep, stretched) {
            (None, _) | (_, true) => 1,
            (Some(_), false) => opts.gesture_repeat.saturating_sub(copies).max(1),
        };
        match (held_out, stretched) {
            (true, false) => {
                val.push(i);
                held_out_train.extend(std::iter::repeat_n(i, times));
                gesture_held_out |= rep.is_some();
            }
            (true, true) => held_out_train.extend(std::iter::repeat_n(i, times)),
            (false, _) => train.extend(std::iter::repeat_n(i, times)),
        }
    }
    // Without a held-out repetition (one rep per gesture) early stopping watches the training clips.
    if val.is_empty() {
        val = train.clone();
        val.dedup();
    }
    for clip in replay {
        train.push(set.clips.len());
        set.clips.push(clip);
    }
    let readout = config.readout();
    let held_out_eval = |net: &Gba| {
        let fast = FastGba::new(net);
        let logits = predict_windows(&fast, &set, sampling, &val, 16, &readout);
        Evaluation::compute(&set, &val, &logits)
    };
    let base_eval = held_out_eval(&net);

    let t_opts = TrainOptions {
        epochs: opts.epochs,
        patience: opts.patience,
        batch: BATCH,
        lr: opts.lr,
        seed: opts.seed,
        augment: true,
        // A short session is a handful of batches: an epoch takes at least MIN_STEPS steps.
        steps_per_epoch: steps_per_epoch(train.len()),
        pretrain_epochs: 0,
        idle_windows: 0.0,
        shards: 2,
        neutral_weight: 1.0,
        // Two dozen held-out clips pick the best epoch partly by chance: the epochs around it,
        // averaged, are a steadier model of the user's face than that one epoch.
        average_tail: opts.average_tail,
        backdrop: opts.backdrop,
        camera_look: 0.0,
        reshape: 0.0,
        luma_gain: 0.0,
        time_budget: (opts.time_budget_s > 0.0)
            .then_some(TimeBudget { seconds: opts.time_budget_s, spare_epochs: SPARE_EPOCHS }),
    };
    let t0 = Instant::now();
    let weights = facepilot_model::folder::weights_of(&base)?;
    let outcome = train_run(
        RunData { set: &set, train: &train, val_set: &set, val: &val },
        &config,
        &t_opts,
        &run_dir,
        Init::Model(weights),
        progress,
    )?;
    let model_path = out.join("model.safetensors");
    outcome.best.save(&config, &model_path)?;
    // The report is on the repetitions the chosen epoch never saw.
    let eval = held_out_eval(&outcome.best);
    write_report(out, &eval, &outcome.state.history)?;
    // Then one more epoch with every repetition: a gesture the base network reads weakly on this
    // face (a full beard over puffed cheeks) is learnt from three repetitions rather than two.
    let final_net = if gesture_held_out {
        let mut all = train;
        all.extend(&held_out_train);
        let last = TrainOptions {
            epochs: 1,
            patience: 1,
            lr: opts.lr * LAST_EPOCH_LR,
            steps_per_epoch: steps_per_epoch(all.len()),
            time_budget: None,
            ..t_opts
        };
        let net = train_run(
            RunData { set: &set, train: &all, val_set: &set, val: &[] },
            &config,
            &last,
            &run_dir.join("all"),
            Init::Model(model_path.clone()),
            // Its steps continue the bar; its epoch line would show a held-out loss it has not.
            &mut |p| {
                if let Progress::Step { step, steps, loss, clips_per_s, .. } = p {
                    progress(Progress::Step { epoch: outcome.state.epochs_done + 1, step, steps, loss, clips_per_s })
                }
            },
        )?
        .best;
        net.save(&config, &model_path)?;
        net
    } else {
        outcome.best
    };
    let final_net = if opts.base_mix > 0.0 {
        let mixed = mix_weights(&facepilot_model::folder::weights_of(&base)?, final_net, opts.base_mix, &config)?;
        mixed.save(&config, &model_path)?;
        mixed
    } else {
        final_net
    };
    let train_seconds = t0.elapsed().as_secs_f64();

    // The profile: the user's bindings, thresholds calibrated on their rest with the new model.
    let (profile, calibration) = calibrated_profile(crops, labels, &config, &final_net, profile);
    let pp = out.join("profile.toml");
    std::fs::write(&pp, profile.to_toml()).map_err(io(&pp))?;
    let report = EnrollReport {
        personal_clips,
        apexes_s,
        held_out: val.len(),
        replay_clips: replay_n,
        base_accuracy: base_eval.accuracy,
        accuracy: eval.accuracy,
        epochs: outcome.state.epochs_done,
        best_epoch: outcome.state.best_epoch,
        averaged_epochs: outcome.averaged_epochs,
        last_epoch_on_every_repetition: gesture_held_out,
        base_mix: opts.base_mix,
        train_seconds,
        stopped_by_time_budget: outcome.out_of_time,
        calibration,
    };
    let rp = out.join("enroll.json");
    std::fs::write(&rp, serde_json::to_string_pretty(&report).unwrap_or_default()).map_err(io(&rp))?;
    // The run folder's checkpoints are the same weights again: keep only its metrics.
    for f in ["best.safetensors", "last.safetensors", "config.json", "base.safetensors"] {
        let _ = std::fs::remove_file(run_dir.join(f));
        let _ = std::fs::remove_file(run_dir.join("all").join(f));
    }
    Ok(report)
}

/// `share` of the weights in `start` (the model fine-tuning started from) and the rest of
/// `tuned`'s, tensor by tensor.
fn mix_weights(start: &Path, mut tuned: Gba, share: f32, config: &GbaConfig) -> Result<Gba, EnrollError> {
    use facepilot_model::weights::{TensorFile, collect};
    let start_w = TensorFile::read(start)?;
    let tuned_w = collect(&mut tuned, "");
    let mixed = TensorFile::weighted_mean(&[(&start_w, f64::from(share)), (&tuned_w, 1.0 - f64::from(share))])
        .map_err(|e| EnrollError::Session(format!("mixing the weights of {} in: {e}", start.display())))?;
    Ok(Gba::from_tensors(config, mixed, &facepilot_model::infer::cpu())?)
}

/// A new class's classifier row and bias imprinted from its clips (after Qi et al., "Low-shot
/// learning with imprinted weights", 2018): the row points along the clips' mean context vector
/// (the input of the classifier), as long as the old rows are on average; the bias puts the
/// class's mean logit on its own clips one above the old classes' best, so it starts out
/// winning on them and training has a margin to refine rather than a class to find. `None`
/// without a clip.
fn imprint(net: &Gba, clips: &[&Clip], sampling: Sampling, size: usize) -> Option<(Vec<f32>, f32)> {
    use burn::prelude::*;
    if clips.is_empty() {
        return None;
    }
    let device = facepilot_model::infer::cpu();
    let per = sampling.frames * 3 * size * size;
    let mut x = vec![0.0f32; clips.len() * per];
    for (dst, c) in x.chunks_exact_mut(per).zip(clips) {
        sampling.fill(c, size, sampling.eval_start(c), dst);
    }
    let clip = Tensor::<5>::from_data(
        burn::tensor::TensorData::new(x, [clips.len(), sampling.frames, 3, size, size]),
        &device,
    );
    let trace = net.forward_trace(clip);
    let context = facepilot_model::infer::rows(trace.context);
    let logits = facepilot_model::infer::rows(trace.logits);
    let d = context[0].len();
    let mean: Vec<f32> = (0..d).map(|i| context.iter().map(|c| c[i]).sum::<f32>() / context.len() as f32).collect();
    let norm = mean.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
    // The old rows' mean length (the classifier keeps PyTorch's `[out, in]`).
    let w = facepilot_model::infer::values(net.fc.weight.val());
    let k = w.len() / d;
    let old_len = w.chunks_exact(d).map(|r| r.iter().map(|v| v * v).sum::<f32>().sqrt()).sum::<f32>() / k as f32;
    let row: Vec<f32> = mean.iter().map(|v| v / norm * old_len).collect();
    let best_old = logits.iter().map(|l| l.iter().copied().fold(f32::MIN, f32::max)).sum::<f32>() / logits.len() as f32;
    let along =
        context.iter().map(|c| c.iter().zip(&row).map(|(a, b)| a * b).sum::<f32>()).sum::<f32>() / context.len() as f32;
    Some((row, best_old + 1.0 - along))
}

fn write_report(out: &Path, eval: &Evaluation, history: &[facepilot_train::EpochRecord]) -> Result<(), EnrollError> {
    let w = |name: &str, text: String| {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(io(&p))
    };
    w("report.md", format!("# Personal model: the held-out repetitions\n\n{}", eval.markdown()))?;
    w("report.json", serde_json::to_string_pretty(eval).unwrap_or_default())?;
    w("confusion.csv", eval.confusion_csv())?;
    facepilot_train::plot::confusion_png(eval, &out.join("confusion.png"))?;
    facepilot_train::plot::per_class_png(eval, &out.join("per_class.png"))?;
    facepilot_train::plot::curves_png(history, &out.join("curves.png"))?;
    Ok(())
}

/// A threshold lowered for a gesture the user's own repetitions reach only weakly stays this far
/// above what their rest reached.
pub const REST_CLEARANCE: f32 = 0.15;
/// … and this far below the weakest repetition's peak.
pub const BELOW_WEAKEST: f32 = 0.1;
/// … and never below this.
pub const LOWEST_THRESHOLD: f32 = 0.4;

/// A resting span's frames this close to a gesture span beside it are left out of the rest's
/// peaks: labels set by eye are off by up to 0.2 s (`../shared/realface/README.md`), and a face
/// starts a gesture a little before its label and ends it after, so the edges of a rest would
/// raise the gesture's threshold above what the gesture itself reaches.
pub const REST_GUARD_S: f64 = 0.3;

/// The frames `a..b` of span `i` that count as the user's rest: the whole span, less
/// [`REST_GUARD_S`] at an edge that touches a gesture span.
fn rest_frames(spans: &[Span], i: usize, fps: f64) -> (usize, usize) {
    let frame = |t: f64| (t * fps).round() as usize;
    let s = &spans[i];
    let gesture = |j: Option<usize>| {
        j.and_then(|j| spans.get(j)).and_then(|n| crate::cut::taught(&n.label)).is_some_and(|c| c != "neutral")
    };
    let touches = |j: usize| (spans[j].end_s - s.start_s).abs() < 1e-6 || (spans[j].start_s - s.end_s).abs() < 1e-6;
    let before = gesture(i.checked_sub(1)) && touches(i - 1);
    let after = gesture(Some(i + 1)) && touches(i + 1);
    let a = frame(s.start_s + if before { REST_GUARD_S } else { 0.0 });
    let b = frame(s.end_s - if after { REST_GUARD_S } else { 0.0 });
    (a, b.max(a))
}

/// Each class's highest probability over `crops[a..b]` as the event stage's vote sees it: the
/// most that `votes` of any `window` consecutive frames all reach (the profile's 3 of 5), so a
/// lone frame's spike, which fires nothing live, sets no threshold. Streamed as live (the window
/// refills after a frame without a face).
fn span_peaks(
    rec: &mut StreamingRecognizer,
    crops: &[Option<Vec<u8>>],
    (a, b): (usize, usize),
    k: usize,
    (votes, window): (usize, usize),
) -> Vec<f32> {
    rec.reset();
    let mut peaks = vec![0.0f32; k];
    let mut recent: std::collections::VecDeque<Vec<f32>> = Default::default();
    for c in &crops[a.min(crops.len())..b.min(crops.len())] {
        let Some(p) = c.as_ref().and_then(|c| rec.push(c)) else {
            if c.is_none() {
                rec.reset();
                recent.clear();
            }
            continue;
        };
        recent.push_back(p);
        if recent.len() > window.max(1) {
            recent.pop_front();
        }
        if recent.len() >= votes.max(1) {
            for (g, peak) in peaks.iter_mut().enumerate() {
                let mut v: Vec<f32> = recent.iter().map(|p| p[g]).collect();
                v.sort_by(|x, y| y.total_cmp(x));
                *peak = peak.max(v[votes.max(1) - 1]);
            }
        }
    }
    peaks
}

/// `base`'s bindings and events with the thresholds set from the user's own session as the new
/// model reads it: a gesture their rest (every neutral and `other` span, less
/// [`REST_GUARD_S`] beside a gesture) already scores gets a
/// threshold above that, as `--calibrate` does ([`facepilot_vision::calibrate`]); a gesture
/// whose weakest repetition barely reaches its threshold gets a lower one, kept
/// [`REST_CLEARANCE`] above the rest. Also what changed, in words.
fn calibrated_profile(
    crops: &[Option<Vec<u8>>],
    labels: &Labels,
    config: &GbaConfig,
    net: &Gba,
    base: &Profile,
) -> (Profile, Vec<String>) {
    use facepilot_vision::calibrate::{CAP, MARGIN};
    let classes = config.classes();
    let k = classes.len();
    let mut profile = base.clone();
    profile.classes = classes.clone();
    if profile.name == "default" {
        profile.name = "personal".into();
    }
    let mut rec = StreamingRecognizer::new(config.clone(), net);
    let fps = f64::from(facepilot_data::clip::FPS);
    let frames =
        |s: &facepilot_vision::labels::Span| ((s.start_s * fps).round() as usize, (s.end_s * fps).round() as usize);
    let vote = (base.events.votes, base.events.window);
    let mut rest = vec![0.0f32; k];
    let mut weakest: Vec<Option<f32>> = vec![None; k];
    for (i, s) in labels.spans.iter().enumerate() {
        match crate::cut::taught(&s.label) {
            Some("neutral") => span_peaks(&mut rec, crops, rest_frames(&labels.spans, i, fps), k, vote)
                .iter()
                .zip(rest.iter_mut())
                .for_each(|(p, r)| *r = r.max(*p)),
            Some(c) => {
                if let Some(g) = classes.iter().position(|x| x == c) {
                    let peak = span_peaks(&mut rec, crops, frames(s), k, vote)[g];
                    weakest[g] = Some(weakest[g].map_or(peak, |w: f32| w.min(peak)));
                }
            }
            None => {}
        }
    }
    let mut changes = Vec::new();
    for (g, name) in classes.iter().enumerate().filter(|(_, c)| *c != "neutral") {
        let t = base.threshold(name);
        let need = rest[g] + MARGIN;
        let set = if need > t {
            let after = if need <= CAP { need } else { 1.01 };
            changes.push(if after <= CAP {
                format!("{name} threshold {t:.2} → {after:.2} (your rest reached {:.2})", rest[g])
            } else {
                format!("{name} off: your rest already scores it {:.2}", rest[g])
            });
            Some(after)
        } else {
            weakest[g].filter(|w| *w < t + 0.05).and_then(|w| {
                let lower = (rest[g] + REST_CLEARANCE).max(w - BELOW_WEAKEST).max(LOWEST_THRESHOLD);
                (lower < t - 0.01).then(|| {
                    changes.push(format!(
                        "{name} threshold {t:.2} → {lower:.2} (your weakest {name} reached {w:.2}, your rest {:.2})",
                        rest[g]
                    ));
                    lower
                })
            })
        };
        if let Some(v) = set {
            profile.thresholds.insert(name.clone(), v);
        }
    }
    (profile, changes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rest_loses_its_edges_only_where_a_gesture_touches_them() {
        let classes: Vec<String> = ["neutral", "smile"].map(String::from).to_vec();
        let text = "0 2 neutral\n2 4 smile\n4 6 neutral\n6 8 other\n8.5 9 smile\n9.5 11 neutral\n";
        let labels = Labels::parse(text, &classes, "test").expect("labels");
        let rest = |i| rest_frames(&labels.spans, i, 30.0);
        assert_eq!(rest(0), (0, 51), "the end that the smile starts at");
        assert_eq!(rest(2), (129, 180), "the start after the smile; `other` after it is rest too");
        assert_eq!(rest(3), (180, 240), "rest beside rest, and a gap before the next smile: whole");
        assert_eq!(rest(5), (285, 330), "half a second after a gesture: whole");
    }
}
