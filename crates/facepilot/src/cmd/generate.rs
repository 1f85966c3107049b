//! `facepilot gen`: the synthetic face-gesture data set, in the FaceGest folder layout.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_data::generate::{GenConfig, contact_sheet, generate};

use super::Common;

/// Arguments of `facepilot gen`.
#[derive(Args, Debug)]
pub struct GenArgs {
    /// Output folder (OUT/<class>/<clip_id>/<frame>.png, subjects.csv, clips.jsonl).
    #[arg(long)]
    out: PathBuf,
    /// Subjects (identities).
    #[arg(long, default_value_t = 20)]
    subjects: usize,
    /// First subject id: give test sets ids that training never used.
    #[arg(long, default_value_t = 0)]
    first_subject: u64,
    /// Clips per class per subject.
    #[arg(long, default_value_t = 4)]
    clips_per_class: usize,
    /// Frames per clip (30 FPS).
    #[arg(long, default_value_t = 16)]
    frames: usize,
    /// Frame side in pixels.
    #[arg(long, default_value_t = 112)]
    size: usize,
    /// Seed: the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fraction of the subjects with a beard, 0–1 (default: about a third, as drawn per identity).
    #[arg(long)]
    beards: Option<f32>,
    /// Fraction of the clips, 0–1, whose background takes the colour of the face's lower edge
    /// (the beard's, else the skin's), the jaw's outline all but lost against it (default: 0).
    #[arg(long, default_value_t = 0.0)]
    camouflage: f32,
    /// Only these classes (comma-separated), e.g. `neutral` for more resting faces; each clip is
    /// the one a full set with the same seed would have.
    #[arg(long, value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// Raise every face's resting brows by this much (face units; real resting brows sit about
    /// 0.04 higher over the lids than ours, read through the face mesh: docs/data.md).
    #[arg(long, default_value_t = 0.0)]
    brow_lift: f32,
    /// Also write a contact sheet (one clip per class, frames around the apex) to this PNG.
    #[arg(long)]
    contact_sheet: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// Runs `facepilot gen`.
pub fn run(a: GenArgs) -> Result<()> {
    anyhow::ensure!(a.size >= 32, "--size must be at least 32");
    anyhow::ensure!(
        a.frames >= 1 && a.subjects >= 1 && a.clips_per_class >= 1,
        "--frames, --subjects and --clips-per-class must be at least 1"
    );
    if let Some(b) = a.beards {
        anyhow::ensure!((0.0..=1.0).contains(&b), "--beards must be a fraction from 0 to 1, not {b}");
    }
    anyhow::ensure!(
        (0.0..=1.0).contains(&a.camouflage),
        "--camouflage must be a fraction from 0 to 1, not {}",
        a.camouflage
    );
    anyhow::ensure!(
        a.brow_lift.is_finite() && (-0.1..=0.1).contains(&a.brow_lift),
        "--brow-lift must be within ±0.1 (face units), not {}",
        a.brow_lift
    );
    if let Some(p) = &a.contact_sheet {
        contact_sheet(a.first_subject, a.seed, 8, a.frames.max(16), a.size, a.beards, a.brow_lift)
            .save(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let c = GenConfig {
        out: a.out.clone(),
        subjects: a.subjects,
        first_subject: a.first_subject,
        clips_per_class: a.clips_per_class,
        frames: a.frames,
        size: a.size,
        beards: a.beards,
        camouflage: a.camouflage,
        classes: a.classes.clone(),
        seed: a.seed,
        brow_lift: a.brow_lift,
    };
    let quiet = a.common.quiet || a.common.json;
    let t0 = std::time::Instant::now();
    let n = generate(&c, |done, total| {
        if !quiet && (done % 50 == 0 || done == total) {
            eprint!("\r{done}/{total} clips");
        }
    })?;
    if !quiet {
        eprintln!();
    }
    if a.common.json {
        println!("{}", serde_json::json!({"out": a.out, "clips": n, "seconds": t0.elapsed().as_secs_f64()}));
    } else {
        println!("wrote {n} clips to {} in {:.1} s", a.out.display(), t0.elapsed().as_secs_f64());
    }
    Ok(())
}
