//! `facepilot train`: trains the GBA network on a FaceGest-style folder, once or k-fold.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::config::Config;
use clap::{Args, ValueEnum};
use facepilot_model::GbaConfig;
use facepilot_train::cv::{self, SplitKind};
use facepilot_train::{ClipSet, Init, Progress, RunData, Sampling, TrainOptions, train_run};
use serde_json::json;

use super::Common;

/// How clips are divided into folds and hold-outs.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Split {
    /// No subject in both parts (needs subjects.csv).
    Subject,
    /// Each class spread evenly (the paper's 5-fold).
    Stratified,
}

/// What a model's input channels hold.
#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum Input {
    /// The crop's red, green and blue.
    Rgb,
    /// The crop's luminance, the face mesh's lips, its brows and outline.
    LumaMesh,
}

/// Arguments of `facepilot train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The data: ROOT/<class>/<clip>/<frame>.png (+ subjects.csv), e.g. from `facepilot gen`;
    /// repeat it to train on several folders as one set.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// The run folder: best/last checkpoints, config.json, metrics.csv (fold_<k>/ for --folds).
    #[arg(long)]
    out: PathBuf,
    /// A separate validation folder for early stopping; without it a fifth of --data is held out.
    #[arg(long)]
    val_data: Option<PathBuf>,
    /// k-fold cross-validation: train k models, report the mean ± std on the held-out folds.
    #[arg(long, default_value_t = 1)]
    folds: usize,
    /// How folds and hold-outs divide the clips.
    #[arg(long, value_enum, default_value_t = Split::Subject)]
    split: Split,
    /// Most epochs (early stopping usually ends sooner).
    #[arg(long, default_value_t = 40)]
    epochs: usize,
    /// Epochs without a better validation loss before stopping.
    #[arg(long, default_value_t = 6)]
    patience: usize,
    /// Input side in pixels (frames are resized to it).
    #[arg(long, default_value_t = 80)]
    size: usize,
    /// Frames per window (T).
    #[arg(long, default_value_t = 8)]
    frames: usize,
    /// Source frames between two sampled frames (the live stream uses the same).
    #[arg(long, default_value_t = 2)]
    stride: usize,
    /// GhostNet width (0.5, 1.0, 1.3, …).
    #[arg(long, default_value_t = 0.5)]
    width: f64,
    /// Clips per step.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Peak learning rate of the clip epochs (Adam, cosine decay); frame pre-training uses twice it.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Steps per epoch (0 = one pass over the training clips).
    #[arg(long, default_value_t = 0)]
    steps_per_epoch: usize,
    /// Seed of splits, sampling and augmentation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Classes to use (comma-separated), in logit order; default: every DESIGN §2 class present.
    #[arg(long, value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// Start the backbone from a bare timm GhostNet safetensors file.
    #[arg(long)]
    init_backbone: Option<PathBuf>,
    /// Fine-tune a trained model: a model folder (its model.safetensors) or a checkpoint file. A
    /// new run in --out from its weights, with no frame pre-training; the other options must
    /// describe its network (--width, --size, --frames, --stride, --classes).
    #[arg(long, conflicts_with_all = ["init_backbone", "resume"])]
    init_model: Option<PathBuf>,
    /// Go on from the run folder's last checkpoint (Adam's moments restart).
    #[arg(long)]
    resume: bool,
    /// No augmentation.
    #[arg(long)]
    no_augment: bool,
    /// Epochs of frame pre-training (single apex frames) before the clip epochs; 0 = none.
    #[arg(long, default_value_t = 30)]
    pretrain_epochs: usize,
    /// Share of gesture clips' training windows taken before the onset or after the end and
    /// labelled neutral (clips longer than a window, e.g. `gen --frames 32`).
    #[arg(long, default_value_t = 0.0)]
    idle_windows: f32,
    /// Parts each batch is split into, their forward and backward passes on threads of their own
    /// (burn's CPU operations alone keep only about 1.2 cores busy); 1 = the whole batch at once.
    #[arg(long, default_value_t = 2)]
    shards: usize,
    /// Weight of neutral windows in the loss, the gestures' being 1: above 1 the model says a
    /// gesture only when surer of it (fewer commands at rest, at some cost in missed gestures).
    #[arg(long, default_value_t = 1.0)]
    neutral_weight: f32,
    /// Share of training windows seen as another camera would give them: saturation, white
    /// balance, gamma, blur or sharpening and noise drawn anew for each (our faces are drawn
    /// through one ideal camera; real ones come through many). 0 = none.
    #[arg(long, default_value_t = 0.0, value_parser = super::share)]
    camera_look: f32,
    /// Share of training windows given a face of other proportions: the width and height
    /// stretched apart and the lower face moved against the upper, the same in every frame
    /// (our drawn faces keep one layout of eyes, mouth and chin; real ones do not). 0 = none.
    #[arg(long, default_value_t = 0.0, value_parser = super::share)]
    reshape: f32,
    /// With --input luma-mesh: share of training windows whose luminance is brightened or
    /// darkened (0.6–1.5×, the same in every frame), the mesh's lines left as drawn (a real
    /// face's light is not our drawn faces'). 0 = none.
    #[arg(long, default_value_t = 0.0, value_parser = super::share)]
    luma_gain: f32,
    /// What the data's frames hold: the camera's RGB, or (`luma-mesh`) a face mesh's lines over
    /// the luminance, as `facepilot mesh-input` writes them; recorded in config.json, so the live
    /// path converts its crops the same way. With --init-model an RGB model's first
    /// convolution is converted to start from (docs/training.md).
    #[arg(long, value_enum, default_value_t = Input::Rgb)]
    input: Input,
    #[command(flatten)]
    common: Common,
}

/// Prints progress: a rewritten line on a terminal, one line per epoch otherwise.
struct Reporter {
    tty: bool,
    quiet: bool,
    prefix: String,
}

impl Reporter {
    fn report(&self, p: Progress) {
        if self.quiet {
            return;
        }
        match p {
            Progress::Step { epoch, step, steps, loss, clips_per_s } if self.tty => {
                let done = step * 24 / steps.max(1);
                eprint!(
                    "\r{}epoch {epoch:>3} [{}{}] {step}/{steps} loss {loss:.4} {clips_per_s:.1} clips/s   ",
                    self.prefix,
                    "#".repeat(done),
                    ".".repeat(24 - done)
                );
            }
            Progress::Step { .. } => {}
            Progress::Pretrain(e) => {
                if self.tty {
                    eprint!("\r");
                }
                eprintln!(
                    "{}frame pre-training epoch {}  loss {:.4} acc {:.2}%  {:.0} s",
                    self.prefix,
                    e.epoch,
                    e.loss,
                    e.acc * 100.0,
                    e.seconds
                );
            }
            Progress::Resumed { epochs_done, best_epoch, bad_epochs, patience } => {
                // Early stopping counts on from the run's best epoch, not from this command.
                eprintln!(
                    "{}resuming after epoch {epochs_done}: best validation loss at epoch {best_epoch}, {bad_epochs} \
                     epochs since; --patience {patience} stops after {} more without a better one",
                    self.prefix,
                    patience - bad_epochs
                );
            }
            Progress::Epoch { record: r, best } => {
                if self.tty {
                    eprint!("\r");
                }
                eprintln!(
                    "{}epoch {:>3}  train loss {:.4} acc {:.2}%  val loss {:.4} acc {:.2}%  lr {:.1e}  {:.0} s{}",
                    self.prefix,
                    r.epoch,
                    r.train_loss,
                    r.train_acc * 100.0,
                    r.val_loss,
                    r.val_acc * 100.0,
                    r.lr,
                    r.seconds,
                    if best { "  *best" } else { "" }
                );
            }
        }
    }
}

fn load(path: &Path, classes: Option<&[String]>, size: usize, span: usize, quiet: bool) -> Result<ClipSet> {
    let t0 = Instant::now();
    // A rewritten count on a terminal; in a log, the final count alone.
    let tty = std::io::stderr().is_terminal();
    let set = ClipSet::load(path, classes, size, span, &|done, total| {
        if !quiet && ((tty && done % 100 == 0) || done == total) {
            eprint!("\rloading {}: {done}/{total} clips", path.display());
        }
    })
    .with_context(|| format!("loading {}", path.display()))?;
    if !quiet {
        eprintln!(" ({:.1} s)", t0.elapsed().as_secs_f64());
        if !set.skipped.is_empty() {
            eprintln!("skipped {} clip folders:", set.skipped.len());
            for (p, why) in set.skipped.iter().take(10) {
                eprintln!("  {p}: {why}");
            }
        }
    }
    Ok(set)
}

/// The `config.json` beside a model's weights (a model folder's or a run folder's), if any.
fn config_beside(weights: &Path) -> Result<Option<GbaConfig>> {
    let Some(path) = facepilot_model::gba::config_path(weights) else { return Ok(None) };
    let config =
        GbaConfig::load(&path).map_err(|e| anyhow::anyhow!("{}: not a model's config: {e}", path.display()))?;
    Ok(Some(config))
}

/// An RGB model's weights with the first convolution converted for the luma-and-mesh input
/// (`facepilot_model::luma_stem`), written with its `config` (`input` set) into
/// `OUT/init_luma_mesh/` as the run's starting point.
fn luma_mesh_start(weights: &Path, config: GbaConfig, out: &Path) -> Result<PathBuf> {
    // The RGB model's partner is not this network's.
    let mut config = config.without_partner();
    config.input = Some(facepilot_model::INPUT_LUMA_MESH.to_string());
    let mut file = facepilot_model::weights::TensorFile::read(weights)?;
    facepilot_model::luma_stem::rgb_to_luma_mesh(&mut file)
        .map_err(|e| anyhow::anyhow!("--init-model {}: {e}", weights.display()))?;
    let dir = out.join("init_luma_mesh");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("model.safetensors");
    file.write(&path)?;
    let config_out = dir.join("config.json");
    config.save(&config_out).with_context(|| format!("writing {}", config_out.display()))?;
    Ok(path)
}

/// Runs `facepilot train`.
pub fn run(a: TrainArgs) -> Result<()> {
    a.common.apply();
    let quiet = a.common.quiet;
    if a.frames == 0 || a.stride == 0 {
        bail!("--frames and --stride must be at least 1");
    }
    if a.luma_gain > 0.0 && a.input != Input::LumaMesh {
        bail!("--luma-gain varies a luma-and-mesh input's luminance: give --input luma-mesh too");
    }
    let sampling = Sampling { frames: a.frames, stride: a.stride };
    let mut set = load(&a.data[0], a.classes.as_deref(), a.size, sampling.span(), quiet)?;
    for more in &a.data[1..] {
        let classes = set.classes.clone();
        set.extend(load(more, Some(&classes), a.size, sampling.span(), quiet)?)
            .with_context(|| format!("adding {}", more.display()))?;
    }
    let val_set = match &a.val_data {
        Some(p) => {
            let v = load(p, Some(&set.classes), a.size, sampling.span(), quiet)?;
            Some(v)
        }
        None => None,
    };
    let mut config = GbaConfig::new()
        .with_width(a.width)
        .with_num_classes(set.classes.len())
        .with_image_size(a.size)
        .with_frames(a.frames)
        .with_frame_stride(a.stride)
        .with_class_names(set.classes.clone());
    if a.input == Input::LumaMesh {
        config.input = Some(facepilot_model::INPUT_LUMA_MESH.to_string());
    }
    config.validate().map_err(|e| anyhow::anyhow!("invalid model settings: {e}"))?;
    let opts = TrainOptions {
        epochs: a.epochs,
        patience: a.patience,
        batch: a.batch,
        lr: a.lr,
        seed: a.seed,
        augment: !a.no_augment,
        steps_per_epoch: a.steps_per_epoch,
        pretrain_epochs: if a.resume || a.init_model.is_some() { 0 } else { a.pretrain_epochs },
        idle_windows: a.idle_windows,
        neutral_weight: a.neutral_weight,
        shards: a.shards.max(1),
        average_tail: false,
        backdrop: 0.0,
        camera_look: a.camera_look,
        reshape: a.reshape,
        luma_gain: a.luma_gain,
        time_budget: None,
    };
    let kind = match a.split {
        Split::Subject => SplitKind::Subject,
        Split::Stratified => SplitKind::Stratified,
    };
    let init_model = a.init_model.as_ref().map(|p| if p.is_dir() { p.join("model.safetensors") } else { p.clone() });
    if let Some(p) = &init_model
        && !p.is_file()
    {
        bail!(
            "--init-model {}: no such model (a model folder with model.safetensors, or a checkpoint file)",
            p.display()
        );
    }
    let init_model = match init_model {
        Some(p) => match (a.input, config_beside(&p)?) {
            (Input::LumaMesh, Some(c)) if !c.luma_mesh() => Some(luma_mesh_start(&p, c, &a.out)?),
            (Input::LumaMesh, None) => {
                bail!("--init-model {}: reading the config.json beside it: none there", p.display())
            }
            (Input::Rgb, Some(c)) if c.luma_mesh() => {
                bail!(
                    "--init-model {} reads the luminance-and-mesh input: train it with --input luma-mesh",
                    p.display()
                )
            }
            _ => Some(p),
        },
        None => None,
    };
    let init = || match (&init_model, &a.init_backbone, a.resume) {
        (_, _, true) => Init::Resume,
        (Some(p), _, false) => Init::Model(p.clone()),
        (None, Some(p), false) => Init::Backbone(p.clone()),
        (None, None, false) => Init::Fresh,
    };
    let all: Vec<usize> = (0..set.clips.len()).collect();
    let tty = std::io::stderr().is_terminal();
    if !quiet {
        eprintln!(
            "{} clips, {} classes; model width {} at {}², T={} stride {}; {} threads",
            set.clips.len(),
            set.classes.len(),
            a.width,
            a.size,
            a.frames,
            a.stride,
            a.common.threads
        );
    }

    if a.folds <= 1 {
        let (train, val, vset) = match &val_set {
            Some(v) => (all.clone(), (0..v.clips.len()).collect(), v),
            None => {
                let (t, v) = cv::holdout(&set, &all, kind, 5, a.seed)?;
                (t, v, &set)
            }
        };
        let rep = Reporter { tty, quiet, prefix: String::new() };
        let data = RunData { set: &set, train: &train, val_set: vset, val: &val };
        let out = train_run(data, &config, &opts, &a.out, init(), &mut |p| rep.report(p))?;
        let st = &out.state;
        let best = st.history.iter().find(|r| r.epoch == st.best_epoch);
        let summary = json!({
            "run": a.out,
            "train_clips": train.len(),
            "val_clips": val.len(),
            "epochs": st.epochs_done,
            "best_epoch": st.best_epoch,
            "best_val_loss": st.best_val_loss,
            "best_val_acc": best.map(|r| r.val_acc),
            "stopped_early": st.stopped_early,
            "seconds": out.seconds,
            "train_clips_per_s": out.clips_per_s,
        });
        write_json(&a.out.join("summary.json"), &summary)?;
        if a.common.json {
            println!("{summary}");
        } else {
            println!(
                "best epoch {} of {}: val loss {:.4}, val acc {:.2}%; {:.0} s, {:.1} clips/s; weights {}",
                st.best_epoch,
                st.epochs_done,
                st.best_val_loss,
                best.map(|r| r.val_acc * 100.0).unwrap_or(f64::NAN),
                out.seconds,
                out.clips_per_s,
                a.out.join("best.safetensors").display()
            );
        }
        return Ok(());
    }

    let mut progress =
        |f: usize, p: Progress| Reporter { tty, quiet, prefix: format!("fold {}/{} ", f + 1, a.folds) }.report(p);
    let cv = cv::cross_validate(
        &set,
        &config,
        &opts,
        kind,
        a.folds,
        &a.out,
        &init(),
        &mut progress,
        &mut |r: &cv::FoldResult| {
            if !quiet {
                eprintln!(
                    "fold {}/{}: test accuracy {:.2}% on {} clips (best epoch {}, {:.0} s)",
                    r.fold,
                    a.folds,
                    r.accuracy * 100.0,
                    r.test_clips,
                    r.best_epoch,
                    r.seconds
                );
            }
        },
    )?;
    let summary = serde_json::to_value(&cv)?;
    write_json(&a.out.join("cv.json"), &summary)?;
    if a.common.json {
        println!("{summary}");
    } else {
        println!(
            "{}-fold {:?} cross-validation: accuracy {:.2}% ± {:.2}, macro F1 {:.4} ± {:.4} ({})",
            a.folds,
            kind,
            cv.accuracy_mean * 100.0,
            cv.accuracy_std * 100.0,
            cv.macro_f1_mean,
            cv.macro_f1_std,
            a.out.join("cv.json").display()
        );
    }
    Ok(())
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    std::fs::write(path, serde_json::to_string_pretty(v)?).with_context(|| format!("writing {}", path.display()))
}
