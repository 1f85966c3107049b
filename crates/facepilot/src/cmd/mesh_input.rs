//! `facepilot mesh-input`: a data folder's frames turned into the luma-and-mesh input
//! (`facepilot_vision::mesh_input`), for training and evaluating a model that reads it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use facepilot_data::dataset::is_picture;
use facepilot_gestures::{Square, crop_resize};
use facepilot_vision::mesh_input::{MeshInput, eye_box, soften_luma};

use super::Common;

/// Arguments of `facepilot mesh-input`.
#[derive(Args, Debug)]
pub struct MeshInputArgs {
    /// A data folder (ROOT/<class>/<clip>/<frame>.png|jpg, as `facepilot gen` writes).
    #[arg(long)]
    data: PathBuf,
    /// The converted folder: the same layout, every frame a PNG of the luminance and the face
    /// mesh's lines (non-square frames cut to their centred square, as training reads them);
    /// every other file (subjects.csv, clips.jsonl) copied.
    #[arg(long)]
    out: PathBuf,
    /// For training data: in this share of the clips (chosen by the clip's folder name, the
    /// same on every run), blur the luminance and halve its contrast, so a network trained on
    /// them reads the mouth and brows from the mesh's lines (`mesh_input::soften_luma`). 0 = none.
    #[arg(long, default_value_t = 0.0, value_parser = super::share)]
    soften_luma: f32,
    /// The softening's blur: a box of this radius (px), twice.
    #[arg(long, default_value_t = 3)]
    soften_radius: usize,
    /// Leave the eyes sharp in the softened clips (a box around the mesh's lids and corners):
    /// blinks and winks are read from the luminance alone, so a softened blink otherwise looks
    /// like a resting face.
    #[arg(long)]
    soften_keep_eyes: bool,
    #[command(flatten)]
    common: Common,
}

/// Runs `facepilot mesh-input`.
pub fn run(a: MeshInputArgs) -> Result<()> {
    if !a.data.is_dir() {
        bail!("--data {}: no such folder", a.data.display());
    }
    let (src, dst) = (a.data.canonicalize()?, absolute(&a.out)?);
    if dst.starts_with(&src) {
        bail!("--out {} lies inside --data {}: give another folder", a.out.display(), a.data.display());
    }
    let mut pictures = Vec::new();
    let mut others = Vec::new();
    walk(&a.data, Path::new(""), &mut pictures, &mut others)?;
    if pictures.is_empty() {
        bail!("--data {}: no PNG or JPEG frames in it", a.data.display());
    }
    for rel in &others {
        let to = a.out.join(rel);
        create_parent(&to)?;
        std::fs::copy(a.data.join(rel), &to).with_context(|| format!("copying to {}", to.display()))?;
    }
    let quiet = a.common.quiet || a.common.json;
    let (t0, done) = (Instant::now(), AtomicUsize::new(0));
    let threads = a.common.threads.max(1);
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|k| {
                let (pictures, done, a) = (&pictures, &done, &a);
                s.spawn(move || -> Result<()> {
                    let mut mesh = MeshInput::new().map_err(anyhow::Error::msg)?;
                    for rel in pictures.iter().skip(k).step_by(threads) {
                        let soften = (softened(rel, a.soften_luma))
                            .then_some(Soften { radius: a.soften_radius, keep_eyes: a.soften_keep_eyes });
                        convert(&mut mesh, &a.data.join(rel), &a.out.join(rel).with_extension("png"), soften)?;
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if !quiet && (n % 500 == 0 || n == pictures.len()) {
                            eprint!("\r{n}/{} frames", pictures.len());
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a worker panicked")))).collect()
    });
    if !quiet {
        eprintln!();
    }
    results.into_iter().collect::<Result<Vec<()>>>()?;
    let seconds = t0.elapsed().as_secs_f64();
    if a.common.json {
        println!("{}", serde_json::json!({"out": a.out, "frames": pictures.len(), "seconds": seconds}));
    } else {
        println!("wrote {} frames to {} in {seconds:.1} s", pictures.len(), a.out.display());
    }
    Ok(())
}

/// Whether the frame `rel`'s clip is one of the `share` whose luminance is softened: by a hash
/// of the clip's folder, so every frame of a clip is treated alike.
fn softened(rel: &Path, share: f32) -> bool {
    let clip = rel.parent().unwrap_or(rel).to_string_lossy();
    // FNV-1a: stable across runs and platforms, unlike std's hasher.
    let h = clip.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    ((h >> 11) as f64 / (1u64 << 53) as f64) < share as f64
}

/// How a softened clip's frames are softened.
#[derive(Clone, Copy)]
struct Soften {
    radius: usize,
    keep_eyes: bool,
}

/// One frame: its centred square through the face mesh (its luminance softened, if asked),
/// written as a PNG.
fn convert(mesh: &mut MeshInput, from: &Path, to: &Path, soften: Option<Soften>) -> Result<()> {
    let img = image::open(from).with_context(|| format!("reading {}", from.display()))?.to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let side = w.min(h);
    let crop = if w == h { img.into_raw() } else { crop_resize(img.as_raw(), w, h, Square::centred(w, h), side) };
    let (mut out, found) = mesh.convert_with_mesh(&crop, side);
    if let Some(Soften { radius, keep_eyes }) = soften {
        let keep = if keep_eyes { found.as_ref().and_then(eye_box) } else { None };
        soften_luma(&mut out, side, radius, keep);
    }
    create_parent(to)?;
    image::save_buffer(to, &out, side as u32, side as u32, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", to.display()))
}

/// Every file under `root/rel`, pictures and others apart, as paths relative to `root`.
fn walk(root: &Path, rel: &Path, pictures: &mut Vec<PathBuf>, others: &mut Vec<PathBuf>) -> Result<()> {
    let dir = root.join(rel);
    let mut entries: Vec<_> =
        std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?.filter_map(|e| e.ok()).collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let rel = rel.join(e.file_name());
        if e.path().is_dir() {
            walk(root, &rel, pictures, others)?;
        } else if is_picture(&rel) {
            pictures.push(rel);
        } else {
            others.push(rel);
        }
    }
    Ok(())
}

fn create_parent(path: &Path) -> Result<()> {
    match path.parent() {
        Some(p) => std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display())),
        None => Ok(()),
    }
}

fn absolute(p: &Path) -> Result<PathBuf> {
    Ok(if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir()?.join(p) })
}
