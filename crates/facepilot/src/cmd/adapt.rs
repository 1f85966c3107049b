//! `facepilot adapt --real PATH… --out DIR`: the model's BatchNorm statistics measured again on
//! real faces mixed with drawn ones (`facepilot_train::adapt`), no labels needed. Real faces
//! come from photographs (every face the detector is sure of) and recordings (the tracked face
//! of each frame), cropped by the same face front end as `control`; drawn frames are rendered
//! by our generator on the spot.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use facepilot_data::clip::ClipSpec;
use facepilot_data::dataset::{is_picture, pictures_in};
use facepilot_data::rng::Rng;
use facepilot_gestures::{CLASSES, Square, crop_resize};
use facepilot_train::adapt::{AdaptOptions, FramePool, WARM_UP, adapt_batchnorm};
use facepilot_vision::blazeface::{BlazeFace, Detection};
use facepilot_vision::face::{FaceFinder, START_SCORE, aligned, matching};
use facepilot_vision::{Pace, SourceOptions};
use serde::Serialize;

/// Arguments of `facepilot adapt`.
#[derive(Args, Debug)]
pub struct AdaptArgs {
    /// The model folder to start from.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// Real faces, repeatable: a photograph (PNG or JPEG: every face in it), a folder of
    /// photographs, a video file, or a frame source (video:FILE, frames:DIR[@FPS],
    /// replay:FILE: the tracked face of each frame). Each face of a photograph, and each
    /// recording, is drawn as often as the others.
    #[arg(long, required = true, value_name = "PATH")]
    real: Vec<String>,
    /// The folder to write the adapted model to (model.safetensors, config.json, the profile
    /// if the model has one, and adapt.json: what it was measured on).
    #[arg(long)]
    out: PathBuf,
    /// The share of the measured frames that are real faces (0–1); the rest are drawn faces,
    /// so the model still reads ours.
    #[arg(long, default_value_t = 0.3, value_parser = share)]
    real_share: f64,
    /// A recording's frames kept: every Nth.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// Drawn frames rendered to mix in (random subjects, gestures and moments).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    drawn: u64,
    /// Batches of frames run through the network.
    #[arg(long, default_value_t = 100)]
    batches: usize,
    /// Frames a batch.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Seed of the drawn frames and of the order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the real face crops measured on here, as PNGs (to look at what the model sees).
    #[arg(long, value_name = "DIR")]
    crops: Option<PathBuf>,
    /// No progress output.
    #[arg(short, long)]
    quiet: bool,
}

fn share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("{s:?}: a share within 0–1")),
    }
}

/// What `adapt.json` records.
#[derive(Serialize)]
struct Record<'a> {
    from: &'a Path,
    real: Vec<(String, usize)>,
    real_share: f64,
    drawn: u64,
    batches: usize,
    batch: usize,
    warm_up: usize,
    seed: u64,
}

/// Every face of a photograph the detector is sure of, one crop each. The short-range detector
/// sees a 128-pixel view: the whole picture, then halves of it overlapping by half, find the
/// small faces of a group too; each face is then looked at again in the square a tracked face
/// is looked for in (twice its crop), as `control` would see it, and cropped from there.
fn photo_faces(path: &Path, size: usize, detector: &mut BlazeFace) -> Result<Vec<Vec<u8>>> {
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?.to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let rgb = img.into_raw();
    let mut views = vec![Square::around(w, h)];
    let side = w.min(h) as f32 / 2.0;
    let steps = |n: usize| ((2.0 * n as f32 / side).ceil() as usize).max(2) - 1;
    for j in 0..steps(h) {
        for i in 0..steps(w) {
            let x = (i as f32 * side / 2.0).min(w as f32 - side);
            let y = (j as f32 * side / 2.0).min(h as f32 - side);
            views.push(Square { x, y, side });
        }
    }
    let mut faces: Vec<Detection> = Vec::new();
    for v in views {
        for d in detector.detect(&rgb, w, h, v).into_iter().filter(|d| d.face.score >= START_SCORE) {
            match faces.iter_mut().find(|f| f.face.iou(&d.face) > 0.3) {
                Some(f) if f.face.score < d.face.score => *f = d,
                Some(_) => {}
                None => faces.push(d),
            }
        }
    }
    Ok(faces
        .iter()
        .map(|d| {
            let (cx, cy, side) = aligned(d);
            let near = detector.detect(&rgb, w, h, Square { x: cx - side, y: cy - side, side: 2.0 * side });
            let (cx, cy, side) = aligned(&matching(&near, &d.face).unwrap_or(*d));
            crop_resize(&rgb, w, h, Square { x: cx - side / 2.0, y: cy - side / 2.0, side }, size)
        })
        .collect())
}

/// The tracked face of every `every`th frame of a recording.
fn recording_faces(spec: &str, size: usize, every: u64) -> Result<Vec<Vec<u8>>> {
    let opts = SourceOptions { pace: Pace::Fast, seconds: f32::INFINITY, ..SourceOptions::default() };
    let mut source = facepilot_vision::source::open(spec, &opts).with_context(|| format!("opening {spec}"))?;
    let mut finder = FaceFinder::new(300).map_err(anyhow::Error::msg)?;
    let mut crops = Vec::new();
    while let Some(f) = source.next_frame()? {
        let Some(found) = finder.find(&f.rgb, f.width, f.height, f.captured_at_us) else { continue };
        if f.index % every == 0 {
            crops.push(crop_resize(&f.rgb, f.width, f.height, found.crop, size));
        }
    }
    Ok(crops)
}

/// Drawn frames at the model's size: random subjects, gestures, clips and moments.
fn drawn_frames(n: u64, size: usize, seed: u64) -> Vec<Vec<u8>> {
    const FRAMES: usize = 16;
    let mut rng = Rng::derive(seed, 0xadab, 0);
    (0..n)
        .map(|i| {
            let class = rng.below(CLASSES.len());
            let subject = rng.below(100_000) as u64;
            ClipSpec::new(class, subject, FRAMES, seed, i).render(rng.below(FRAMES), size)
        })
        .collect()
}

/// Runs `facepilot adapt`.
pub fn run(a: AdaptArgs) -> Result<()> {
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let size = config.image_size;
    let say = |s: String| {
        if !a.quiet {
            eprintln!("{s}");
        }
    };
    let mut detector = BlazeFace::new().map_err(anyhow::Error::msg)?;
    // (name, crops, a photograph's: each of its faces is a group of its own; a recording is one)
    let mut found: Vec<(String, Vec<Vec<u8>>, bool)> = Vec::new();
    for r in &a.real {
        let path = Path::new(r);
        if path.is_dir() {
            let photos = pictures_in(path).with_context(|| format!("reading {}", path.display()))?;
            if photos.is_empty() {
                bail!("{}: no PNG or JPEG photographs in it", path.display());
            }
            for p in photos {
                found.push((p.display().to_string(), photo_faces(&p, size, &mut detector)?, true));
            }
        } else if is_picture(path) {
            found.push((r.clone(), photo_faces(path, size, &mut detector)?, true));
        } else {
            // A path (there or not: its error names it) is a video file; else a source spec.
            let spec = if path.exists() || !r.contains(':') { format!("video:{r}") } else { r.clone() };
            if matches!(spec.split(':').next(), Some("synthetic" | "camera")) {
                bail!("--real {r}: a source that does not end; give a recording (video:FILE, frames:DIR, replay:FILE)");
            }
            found.push((r.clone(), recording_faces(&spec, size, a.every)?, false));
        }
    }
    let (mut real, mut record) = (FramePool::default(), Vec::new());
    if let Some(dir) = &a.crops {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    for (k, (name, crops, photo)) in found.into_iter().enumerate() {
        say(format!("{name}: {} face crop(s)", crops.len()));
        if let Some(dir) = &a.crops {
            for (i, c) in crops.iter().enumerate() {
                super::save_crop(&dir.join(format!("{k:02}_{i:05}.png")), size as u32, c.clone())?;
            }
        }
        record.push((name, crops.len()));
        if photo {
            real.groups.extend(crops.into_iter().map(|c| vec![c]));
        } else if !crops.is_empty() {
            real.groups.push(crops);
        }
    }
    if real.is_empty() && a.real_share > 0.0 {
        bail!("no face found in any of --real {}", a.real.join(", "));
    }
    say(format!("rendering {} drawn frames", a.drawn));
    let drawn = FramePool { groups: vec![drawn_frames(a.drawn, size, a.seed)] };
    let opts = AdaptOptions { batches: a.batches, batch: a.batch, real_share: a.real_share, seed: a.seed };
    let tty = !a.quiet && std::io::stderr().is_terminal();
    let adapted = adapt_batchnorm(&net, &config, &real, &drawn, &opts, &mut |done, all| {
        if tty {
            eprint!("\rmeasuring: batch {done}/{all}");
            if done == all {
                eprintln!();
            }
        }
    })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    adapted.save(&config, &a.out.join("model.safetensors"))?;
    // The partner (if any) reads the mesh's lines, not these statistics: it goes along as it was.
    facepilot_model::folder::copy_partner(&a.model, &config, &a.out)?;
    let profile = a.model.join("profile.toml");
    if profile.is_file() {
        std::fs::copy(&profile, a.out.join("profile.toml"))
            .with_context(|| format!("copying {}", profile.display()))?;
    }
    let rec = Record {
        from: &a.model,
        real: record,
        real_share: a.real_share,
        drawn: a.drawn,
        batches: a.batches,
        batch: a.batch,
        warm_up: WARM_UP,
        seed: a.seed,
    };
    let json = a.out.join("adapt.json");
    std::fs::write(&json, serde_json::to_string_pretty(&rec)?)
        .with_context(|| format!("writing {}", json.display()))?;
    say(format!(
        "adapted model in {}: {} real face group(s), real share {}",
        a.out.display(),
        real.groups.len(),
        a.real_share
    ));
    Ok(())
}
