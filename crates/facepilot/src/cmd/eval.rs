//! `facepilot eval`: a trained model on a data folder — accuracy, the per-class table, the
//! confusion matrix (CSV and PNG), the training curves, per-subject and per-lighting accuracy.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_model::GbaConfig;
use facepilot_model::config::{check_neutral_bias, check_zoom_view};
use facepilot_model::engine::FastGba;
use facepilot_model::folder::Partner;
use facepilot_train::metrics::read_metrics;
use facepilot_train::{ClipSet, Evaluation, Sampling, plot};
use facepilot_train::{predict_windows, predict_windows_earlier};

use super::Common;

/// Arguments of `facepilot eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A model folder (model.safetensors or best.safetensors + config.json) or a weights file.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// The data: ROOT/<class>/<clip>/<frame>.png (+ subjects.csv, clips.jsonl).
    #[arg(long)]
    data: PathBuf,
    /// Where to write report.md, report.json, confusion.csv/.png, per_class.png and curves.png.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Clips per inference batch.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Average each clip's logits with its mirror image's (`true`/`false`); default: as the
    /// model's config.json says (`flip_average`), which is how the stream runs it too.
    #[arg(long, value_name = "BOOL")]
    flip_average: Option<bool>,
    /// Also classify each window zoomed by this factor about its centre (and its mirror, with
    /// the mirror view on), averaging the views; 1 for none; default: the config's `zoom_view`.
    #[arg(long, value_name = "FACTOR", value_parser = zoom_factor)]
    zoom_view: Option<f32>,
    /// Add this to neutral's logit once the views are averaged; default: the config's
    /// `neutral_bias` (absent: 0).
    #[arg(long, value_name = "BIAS", allow_negative_numbers = true, value_parser = logit_bias)]
    neutral_bias: Option<f32>,
    /// Also write each clip's logits (as read: the views' mean plus the bias) as CSV: clip_id,
    /// subject, truth, then one column a class.
    #[arg(long, value_name = "FILE")]
    scores: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// `--zoom-view`: what a config's `zoom_view` may be.
fn zoom_factor(s: &str) -> Result<f32, String> {
    check_zoom_view(s.parse().map_err(|_| format!("{s:?} is not a number"))?)
}

/// `--neutral-bias`: what a config's `neutral_bias` may be.
fn logit_bias(s: &str) -> Result<f32, String> {
    check_neutral_bias(s.parse().map_err(|_| format!("{s:?} is not a number"))?)
}

/// Each clip's logits as CSV: `clip_id,subject,truth,<class>…`, one row a clip.
fn scores_csv(set: &ClipSet, logits: &[f32]) -> String {
    let k = set.classes.len();
    let mut out = format!("clip_id,subject,truth,{}\n", set.classes.join(","));
    for (clip, row) in set.clips.iter().zip(logits.chunks_exact(k)) {
        let values: Vec<String> = row.iter().map(|v| format!("{v:.5}")).collect();
        let subject = clip.subject.as_deref().unwrap_or("");
        out += &format!("{},{subject},{},{}\n", clip.clip_id, set.classes[clip.label], values.join(","));
    }
    out
}

/// Every frame brought into a network's exposure range (`GbaConfig::exposure`), as the live path
/// brings each crop; none: as they are.
fn expose_all(set: &mut ClipSet, range: Option<[f32; 2]>) {
    let Some(range) = range else { return };
    let size = set.size;
    set.clips.iter_mut().flat_map(|c| c.frames.iter_mut()).for_each(|f| {
        facepilot_gestures::expose(f, size, range);
    });
}

/// A partner's logits of every clip in `idx`, its input made from the clips' RGB as the live path
/// makes it (the face mesh's lines, for a luma-and-mesh partner), read with its own views, of
/// the windows ending a frame earlier (its own `exposure`, if any, first).
fn partner_logits(partner: &Partner, set: &ClipSet, idx: &[usize], batch: usize, threads: usize) -> Result<Vec<f32>> {
    let c = &partner.config;
    // A copy of the clips only for a partner that reads them otherwise: exposed, converted.
    let converted;
    let set = if c.luma_mesh() || c.exposure.is_some() {
        let mut own = set.clone();
        expose_all(&mut own, c.exposure);
        if c.luma_mesh() {
            let mut frames: Vec<&mut Vec<u8>> = own.clips.iter_mut().flat_map(|clip| clip.frames.iter_mut()).collect();
            facepilot_vision::mesh_input::convert_all(&mut frames, set.size, c.soften_luma, threads)
                .map_err(anyhow::Error::msg)?;
        }
        converted = own;
        &converted
    } else {
        set
    };
    let sampling = Sampling { frames: c.frames, stride: c.frame_stride };
    // A frame behind, as the stream reads the partner.
    Ok(predict_windows_earlier(&FastGba::new(&partner.net), set, sampling, idx, batch, &c.readout(), 1))
}

/// Runs `facepilot eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    a.common.apply();
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let sampling = Sampling { frames: config.frames, stride: config.frame_stride };
    let classes = config.classes();
    let quiet = a.common.quiet || a.common.json;
    // A rewritten count on a terminal; in a log, the final count alone.
    let tty = std::io::stderr().is_terminal();
    let mut set = ClipSet::load(&a.data, Some(&classes), config.image_size, sampling.span(), &|done, total| {
        if !quiet && ((tty && done % 100 == 0) || done == total) {
            eprint!("\rloading {done}/{total} clips");
        }
    })
    .with_context(|| format!("loading {}", a.data.display()))?;
    if !quiet {
        eprintln!();
        if !set.skipped.is_empty() {
            eprintln!("skipped {} clip folders (e.g. {}: {})", set.skipped.len(), set.skipped[0].0, set.skipped[0].1);
        }
    }
    let fast = FastGba::new(&net);
    let idx: Vec<usize> = (0..set.clips.len()).collect();
    let t0 = std::time::Instant::now();
    let readout = GbaConfig {
        flip_average: a.flip_average.or(config.flip_average),
        zoom_view: a.zoom_view.or(config.zoom_view),
        neutral_bias: a.neutral_bias.or(config.neutral_bias),
        ..config.clone()
    }
    .readout();
    // A partner reads the same clips as the live path gives it each crop (by its own config, from
    // the clips as loaded: first), the readings fused.
    let partner = facepilot_model::folder::load_partner(&a.model, &config)?;
    let theirs = partner
        .as_ref()
        .map(|partner| {
            if !quiet {
                eprintln!(
                    "fused with its partner {} (its share {}, gain {}): converting the clips for it",
                    config.partner.as_deref().unwrap_or_default(),
                    partner.weight,
                    partner.gain
                );
            }
            partner_logits(partner, &set, &idx, a.batch, a.common.threads)
        })
        .transpose()?;
    expose_all(&mut set, config.exposure);
    let mut logits = predict_windows(&fast, &set, sampling, &idx, a.batch, &readout);
    if let (Some(partner), Some(theirs)) = (&partner, &theirs) {
        logits = facepilot_model::infer::fuse_rows(&logits, theirs, classes.len(), partner.weight, partner.gain);
    }
    let seconds = t0.elapsed().as_secs_f64();
    let e = Evaluation::compute(&set, &idx, &logits);
    if let Some(path) = &a.scores {
        std::fs::write(path, scores_csv(&set, &logits)).with_context(|| format!("writing {}", path.display()))?;
    }

    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let w = |name: &str, text: String| {
            let p = out.join(name);
            std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
        };
        w("report.md", format!("# Evaluation of {} on {}\n\n{}", a.model.display(), a.data.display(), e.markdown()))?;
        w("report.json", serde_json::to_string_pretty(&e)?)?;
        w("confusion.csv", e.confusion_csv())?;
        plot::confusion_png(&e, &out.join("confusion.png"))?;
        plot::per_class_png(&e, &out.join("per_class.png"))?;
        let metrics =
            if a.model.is_dir() { a.model.join("metrics.csv") } else { a.model.with_file_name("metrics.csv") };
        if metrics.is_file() {
            let history = read_metrics(&metrics)?;
            plot::curves_png(&history, &out.join("curves.png"))?;
        }
    }
    if a.common.json {
        let mut v = serde_json::to_value(&e)?;
        v["seconds"] = serde_json::json!(seconds);
        println!("{v}");
    } else {
        println!("{}", e.markdown());
        println!("{} clips in {seconds:.1} s", e.clips);
        if let Some(out) = &a.out {
            println!("report, confusion matrix and curves in {}", out.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use facepilot_train::Clip;

    use super::*;

    #[test]
    fn a_zoom_factor_and_a_bias_are_checked() {
        assert_eq!(zoom_factor("1.04"), Ok(1.04));
        assert_eq!(zoom_factor("1"), Ok(1.0));
        for bad in ["0", "3", "inf", "NaN", "big", ""] {
            assert!(zoom_factor(bad).is_err(), "{bad}");
        }
        assert_eq!(logit_bias("-0.5"), Ok(-0.5));
        for bad in ["11", "inf", "NaN", "x"] {
            assert!(logit_bias(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_scores_csv_has_a_row_a_clip_and_a_column_a_class() {
        let clip = |id: &str, label, subject: Option<&str>| Clip {
            label,
            clip_id: id.into(),
            subject: subject.map(Into::into),
            condition: None,
            apex: None,
            active: None,
            frames: Vec::new(),
        };
        let set = ClipSet {
            classes: vec!["neutral".into(), "smile".into()],
            size: 8,
            clips: vec![clip("s1_neutral_000", 0, Some("1")), clip("x_smile", 1, None)],
            skipped: Vec::new(),
        };
        let csv = scores_csv(&set, &[0.5, -1.25, 2.0, 3.0]);
        assert_eq!(
            csv,
            "clip_id,subject,truth,neutral,smile\ns1_neutral_000,1,neutral,0.50000,-1.25000\nx_smile,,smile,2.00000,3.00000\n"
        );
    }
}
