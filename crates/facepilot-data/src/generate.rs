//! Writes a synthetic data set in the FaceGest folder layout:
//! `OUT/<class>/<clip_id>/<frame>.png`, `OUT/subjects.csv` (`clip_id,subject_id`) and
//! `OUT/clips.jsonl` (each clip's class, subject, timing and lighting).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::clip::ClipSpec;
use crate::face::Identity;
use crate::rng::Rng;
use facepilot_gestures::CLASSES;

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenConfig {
    /// Output folder.
    pub out: PathBuf,
    /// Number of subjects.
    pub subjects: usize,
    /// First subject id (test sets use ids disjoint from training's).
    pub first_subject: u64,
    /// Clips per class per subject.
    pub clips_per_class: usize,
    /// Frames per clip.
    pub frames: usize,
    /// Side in pixels.
    pub size: usize,
    /// Seed.
    pub seed: u64,
    /// The fraction of subjects with a beard, if not the usual one (`face::BEARD_CHANCE`).
    pub beards: Option<f32>,
    /// The fraction of clips whose background takes the colour of the lower face's edge
    /// (`Scene::camouflage`); 0 leaves every clip as it was.
    pub camouflage: f32,
    /// Only these classes (DESIGN §2 names), if not all; a clip is the same as in a full set.
    pub classes: Option<Vec<String>>,
    /// Added to every subject's resting brow height above the eye (`Identity::brow_gap`, in face
    /// units); 0 leaves every face as it was. Real resting brows sit higher over the lids than
    /// ours, by about 0.04 (docs/research/face-mesh.md, read through the face mesh).
    pub brow_lift: f32,
}

/// A failure writing the data set.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// An I/O error, with the path.
    #[error("{path}: {source}")]
    Io {
        /// Where.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A PNG could not be encoded.
    #[error("{path}: {message}")]
    Png {
        /// Where.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// `classes` names something that is not a class.
    #[error("{0}")]
    Class(String),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> GenError + '_ {
    move |source| GenError::Io { path: path.to_path_buf(), source }
}

/// Writes the data set; `progress(done, total)` is called after each clip.
pub fn generate(c: &GenConfig, mut progress: impl FnMut(usize, usize)) -> Result<usize, GenError> {
    let chosen: Vec<(usize, &str)> = match &c.classes {
        None => CLASSES.iter().copied().enumerate().collect(),
        Some(names) => {
            let mut chosen = Vec::new();
            for n in names {
                let Some(i) = CLASSES.iter().position(|c| c == n) else {
                    return Err(GenError::Class(format!("{n:?} is not a class (the classes: {})", CLASSES.join(", "))));
                };
                chosen.push((i, CLASSES[i]));
            }
            chosen.sort();
            chosen.dedup();
            chosen
        }
    };
    std::fs::create_dir_all(&c.out).map_err(io(&c.out))?;
    let total = c.subjects * chosen.len() * c.clips_per_class;
    let subjects_path = c.out.join("subjects.csv");
    let meta_path = c.out.join("clips.jsonl");
    let mut subjects = std::io::BufWriter::new(std::fs::File::create(&subjects_path).map_err(io(&subjects_path))?);
    let mut meta = std::io::BufWriter::new(std::fs::File::create(&meta_path).map_err(io(&meta_path))?);
    writeln!(subjects, "clip_id,subject_id").map_err(io(&subjects_path))?;
    let mut done = 0;
    for s in 0..c.subjects as u64 {
        let subject = c.first_subject + s;
        for &(class, name) in &chosen {
            for k in 0..c.clips_per_class as u64 {
                let clip_id = format!("s{subject:04}_{name}_{k:03}");
                let spec = clip_spec(class, subject, c.frames, c.seed, k, c.beards, c.camouflage, c.brow_lift);
                let dir = c.out.join(name).join(&clip_id);
                std::fs::create_dir_all(&dir).map_err(io(&dir))?;
                for t in 0..c.frames {
                    let path = dir.join(format!("{t:03}.png"));
                    let rgb = spec.render(t, c.size);
                    image::save_buffer(&path, &rgb, c.size as u32, c.size as u32, image::ExtendedColorType::Rgb8)
                        .map_err(|e| GenError::Png { path: path.clone(), message: e.to_string() })?;
                }
                writeln!(subjects, "{clip_id},{subject}").map_err(io(&subjects_path))?;
                let mut m = serde_json::to_value(&spec).unwrap_or_default();
                m["clip_id"] = serde_json::json!(clip_id);
                m["class_name"] = serde_json::json!(name);
                writeln!(meta, "{m}").map_err(io(&meta_path))?;
                done += 1;
                progress(done, total);
            }
        }
    }
    subjects.flush().map_err(io(&subjects_path))?;
    meta.flush().map_err(io(&meta_path))?;
    Ok(done)
}

/// The clip `k` of `class` for `subject`, its face bearded at the chance `beards` if given, its
/// background the colour of the face's edge at the chance `camouflage`, its brows raised by
/// `brow_lift`.
#[allow(clippy::too_many_arguments)]
fn clip_spec(
    class: usize,
    subject: u64,
    frames: usize,
    seed: u64,
    k: u64,
    beards: Option<f32>,
    camouflage: f32,
    brow_lift: f32,
) -> ClipSpec {
    let mut spec = ClipSpec::new(class, subject, frames, seed, k);
    if let Some(p) = beards {
        spec.scene.identity = Identity::with_beard_chance(subject, p);
    }
    spec.scene.identity.brow_gap += brow_lift;
    if camouflage > 0.0 {
        // A stream of its own, so that every other draw of the clip stays as it was.
        let mut r = Rng::derive(seed ^ 0xCA40, subject.wrapping_mul(31) + class as u64, k);
        if r.chance(camouflage) {
            spec.scene.camouflage(&mut r);
        }
    }
    spec
}

/// A contact sheet: for each class, `frames` frames of one clip side by side (rows = classes),
/// the faces bearded at the chance `beards` if given (as `gen --beards`), their brows raised by
/// `brow_lift` (as `gen --brow-lift`).
pub fn contact_sheet(
    subject: u64,
    seed: u64,
    frames: usize,
    clip_frames: usize,
    size: usize,
    beards: Option<f32>,
    brow_lift: f32,
) -> image::RgbImage {
    let mut sheet = image::RgbImage::new((frames * size) as u32, (CLASSES.len() * size) as u32);
    for (class, _) in CLASSES.iter().enumerate() {
        let spec = clip_spec(class, subject + class as u64, clip_frames, seed, 0, beards, 0.0, brow_lift);
        // Frames spread over the gesture, centred on its apex.
        let apex = spec.timing.apex();
        for j in 0..frames {
            let t = (apex - (frames as f32 / 2.0) * 1.5 + j as f32 * 1.5).round().clamp(0.0, (clip_frames - 1) as f32)
                as usize;
            let rgb = spec.render(t, size);
            for y in 0..size {
                for x in 0..size {
                    let p = &rgb[(y * size + x) * 3..][..3];
                    sheet.put_pixel((j * size + x) as u32, (class * size + y) as u32, image::Rgb([p[0], p[1], p[2]]));
                }
            }
        }
    }
    sheet
}
