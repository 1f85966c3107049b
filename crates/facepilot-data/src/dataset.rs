//! The FaceGest-style folder loader: `ROOT/<class>/<clip_id>/<frame>.png|jpg` (frames in name
//! order) and an optional `ROOT/subjects.csv` (`clip_id,subject_id`).
//!
//! Problems that make the whole set unusable (no folder, unknown class folders, a malformed
//! subjects.csv) are errors; a bad clip (empty, too short, an unreadable frame, another frame
//! size) is skipped and reported with its reason, so one broken clip does not lose the rest.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use facepilot_gestures::CLASSES;

/// One clip on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipFiles {
    /// Class index into [`Dataset::classes`].
    pub class: usize,
    /// The clip folder's name.
    pub clip_id: String,
    /// Its subject, from subjects.csv.
    pub subject: Option<String>,
    /// Frame files in name order.
    pub frames: Vec<PathBuf>,
}

/// A loaded folder.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Class names, in label order.
    pub classes: Vec<String>,
    /// Usable clips.
    pub clips: Vec<ClipFiles>,
    /// Skipped clip folders and why.
    pub skipped: Vec<(PathBuf, String)>,
    /// Frame width and height of every usable clip.
    pub frame_size: Option<(u32, u32)>,
}

/// Why a folder cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Unreadable path.
    #[error("{path}: {source}")]
    Io {
        /// Where.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Folders that are not classes.
    #[error("{root}: unknown class folder(s) {names:?} (known: {known}); pass --classes to select a subset")]
    UnknownClasses {
        /// The data root.
        root: PathBuf,
        /// The folders.
        names: Vec<String>,
        /// The known classes.
        known: String,
    },
    /// A requested class that is not there or not known.
    #[error("class `{0}` is not a known gesture")]
    UnknownRequested(String),
    /// subjects.csv is malformed.
    #[error("{path}:{line}: {message}")]
    Subjects {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Nothing usable.
    #[error("{0}: no usable clips")]
    Empty(PathBuf),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> DataError + '_ {
    move |source| DataError::Io { path: path.to_path_buf(), source }
}

/// Whether `p` names a PNG or JPEG file, by its extension (any case).
pub fn is_picture(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

/// The PNG and JPEG files in `dir`, in natural order (`2.png` before `10.png`).
pub fn pictures_in(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> =
        std::fs::read_dir(dir)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| is_picture(p)).collect();
    files.sort_by(|a, b| crate::natural::natural_path_cmp(a, b));
    Ok(files)
}

fn read_subjects(root: &Path) -> Result<HashMap<String, String>, DataError> {
    let path = root.join("subjects.csv");
    if !path.is_file() {
        return Ok(HashMap::new());
    }
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let mut map = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("clip_id")) {
            continue;
        }
        let mut parts = line.split(',');
        match (parts.next(), parts.next(), parts.next()) {
            (Some(c), Some(s), None) if !c.trim().is_empty() && !s.trim().is_empty() => {
                map.insert(c.trim().to_string(), s.trim().to_string());
            }
            _ => {
                return Err(DataError::Subjects {
                    path,
                    line: i + 1,
                    message: format!("expected `clip_id,subject_id`, got {line:?}"),
                });
            }
        }
    }
    Ok(map)
}

/// Loads `root`; `classes` selects (and orders) a subset, else all of DESIGN §2's that are
/// present, in id order. Clips with fewer than `min_frames` frames are skipped.
pub fn load(root: &Path, classes: Option<&[String]>, min_frames: usize) -> Result<Dataset, DataError> {
    let entries = std::fs::read_dir(root).map_err(io(root))?;
    let mut folders: Vec<String> = Vec::new();
    for e in entries {
        let e = e.map_err(io(root))?;
        if e.path().is_dir() {
            folders.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    folders.sort();
    let classes: Vec<String> = match classes {
        Some(sel) => {
            if let Some(bad) = sel.iter().find(|c| !CLASSES.contains(&c.as_str())) {
                return Err(DataError::UnknownRequested(bad.clone()));
            }
            sel.to_vec()
        }
        None => {
            let unknown: Vec<String> = folders.iter().filter(|f| !CLASSES.contains(&f.as_str())).cloned().collect();
            if !unknown.is_empty() {
                return Err(DataError::UnknownClasses {
                    root: root.to_path_buf(),
                    names: unknown,
                    known: CLASSES.join(", "),
                });
            }
            CLASSES.iter().filter(|c| folders.iter().any(|f| f == *c)).map(|c| c.to_string()).collect()
        }
    };
    let subjects = read_subjects(root)?;
    let mut clips = Vec::new();
    let mut skipped = Vec::new();
    let mut candidates = Vec::new();
    for (class, name) in classes.iter().enumerate() {
        let dir = root.join(name);
        if !dir.is_dir() {
            continue;
        }
        let mut clip_dirs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(io(&dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        clip_dirs.sort_by(|a, b| crate::natural::natural_path_cmp(a, b));
        for cd in clip_dirs {
            let frames = match pictures_in(&cd) {
                Ok(frames) => frames,
                Err(e) => {
                    skipped.push((cd, format!("unreadable: {e}")));
                    continue;
                }
            };
            if frames.is_empty() {
                skipped.push((cd, "no frames".into()));
                continue;
            }
            if frames.len() < min_frames {
                skipped.push((cd, format!("{} frames, shorter than the window of {min_frames}", frames.len())));
                continue;
            }
            let mut size = None;
            let mut bad = None;
            for f in &frames {
                match image::image_dimensions(f) {
                    Ok(d) if size.is_none() || size == Some(d) => size = Some(d),
                    Ok(d) => bad = Some(format!("{}: {}×{} in a clip of {:?}", f.display(), d.0, d.1, size)),
                    Err(e) => bad = Some(format!("{}: unreadable frame: {e}", f.display())),
                }
                if bad.is_some() {
                    break;
                }
            }
            if let Some(why) = bad {
                skipped.push((cd, why));
                continue;
            }
            let clip_id = cd.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let subject = subjects.get(&clip_id).cloned();
            candidates.push((cd, size.unwrap_or_default(), ClipFiles { class, clip_id, subject, frames }));
        }
    }
    // The most common frame size is the data set's; clips of another size are skipped.
    let mut counts: HashMap<(u32, u32), usize> = HashMap::new();
    for (_, size, _) in &candidates {
        *counts.entry(*size).or_default() += 1;
    }
    let frame_size = counts.into_iter().max_by_key(|&(size, n)| (n, std::cmp::Reverse(size))).map(|(size, _)| size);
    for (cd, size, clip) in candidates {
        match frame_size {
            Some(a) if a != size => {
                skipped.push((cd, format!("frames are {}×{}, the data set's are {}×{}", size.0, size.1, a.0, a.1)))
            }
            _ => clips.push(clip),
        }
    }
    if clips.is_empty() {
        return Err(DataError::Empty(root.to_path_buf()));
    }
    Ok(Dataset { classes, clips, skipped, frame_size })
}
