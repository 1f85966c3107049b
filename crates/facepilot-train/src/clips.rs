//! A data set in memory at the model's input size, and the windows of `T` frames (with a frame
//! stride) that training, evaluation and the live stream all cut out of a clip.

use std::collections::HashMap;
use std::path::Path;

use facepilot_data::dataset::{self, Dataset};
use facepilot_data::rng::Rng;
use facepilot_gestures::{Square, crop_resize, normalise_into};
use rayon::prelude::*;

use crate::error::{Result, TrainError};

/// One clip, decoded and resized.
#[derive(Debug, Clone)]
pub struct Clip {
    /// Class id (index into [`ClipSet::classes`]).
    pub label: usize,
    /// The clip's folder name.
    pub clip_id: String,
    /// Subject, from `subjects.csv`.
    pub subject: Option<String>,
    /// Lighting condition, from the renderer's `clips.jsonl`.
    pub condition: Option<String>,
    /// The gesture's apex frame, from `clips.jsonl`.
    pub apex: Option<f32>,
    /// Frames where the gesture is under way (onset, end), from `clips.jsonl`.
    pub active: Option<(f32, f32)>,
    /// Frames, each `size·size·3` interleaved RGB.
    pub frames: Vec<Vec<u8>>,
}

/// A loaded data set.
#[derive(Debug, Clone)]
pub struct ClipSet {
    /// Class names in label order.
    pub classes: Vec<String>,
    /// Frame side.
    pub size: usize,
    /// The clips.
    pub clips: Vec<Clip>,
    /// Clip folders the loader skipped, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// How a window samples a clip: `frames` frames, `stride` source frames apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sampling {
    /// Frames per window (the model's T).
    pub frames: usize,
    /// Source frames between two sampled ones.
    pub stride: usize,
}

/// What the renderer recorded about a clip.
struct Meta {
    apex: Option<f32>,
    active: Option<(f32, f32)>,
    condition: Option<String>,
}

fn read_meta(root: &Path) -> HashMap<String, Meta> {
    let Ok(text) = std::fs::read_to_string(root.join("clips.jsonl")) else { return HashMap::new() };
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| {
            let id = v.get("clip_id")?.as_str()?.to_string();
            let t = v.get("timing");
            let f = |k: &str| t.and_then(|t| t.get(k)).and_then(|x| x.as_f64()).map(|x| x as f32);
            let apex = match (f("onset"), f("rise"), f("hold")) {
                (Some(o), Some(r), Some(h)) => Some(o + r + h / 2.0),
                _ => None,
            };
            let active = match (f("onset"), f("rise"), f("hold"), f("fall")) {
                (Some(o), Some(r), Some(h), Some(fl)) => Some((o, o + r + h + fl)),
                _ => None,
            };
            let condition = v.get("condition").and_then(|c| c.as_str()).map(str::to_string);
            Some((id, Meta { apex, active, condition }))
        })
        .collect()
}

impl ClipSet {
    /// Loads a FaceGest-style folder, resizing every frame (centre square) to `size`.
    /// `progress(done, total)` is called as clips decode.
    pub fn load(
        root: &Path,
        classes: Option<&[String]>,
        size: usize,
        min_frames: usize,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<Self> {
        let ds: Dataset = dataset::load(root, classes, min_frames)?;
        if ds.clips.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: no usable clips ({} skipped{})",
                root.display(),
                ds.skipped.len(),
                ds.skipped.first().map(|(p, why)| format!(", e.g. {}: {why}", p.display())).unwrap_or_default()
            )));
        }
        let meta = read_meta(root);
        let total = ds.clips.len();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let clips: Vec<std::result::Result<Clip, String>> = ds
            .clips
            .par_iter()
            .map(|c| {
                let mut frames = Vec::with_capacity(c.frames.len());
                for f in &c.frames {
                    let img = image::open(f).map_err(|e| format!("{}: {e}", f.display()))?.to_rgb8();
                    let (w, h) = (img.width() as usize, img.height() as usize);
                    frames.push(crop_resize(img.as_raw(), w, h, Square::centred(w, h), size));
                }
                let m = meta.get(&c.clip_id);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(n, total);
                Ok(Clip {
                    label: c.class,
                    clip_id: c.clip_id.clone(),
                    subject: c.subject.clone(),
                    condition: m.and_then(|m| m.condition.clone()),
                    apex: m.and_then(|m| m.apex),
                    active: m.and_then(|m| m.active),
                    frames,
                })
            })
            .collect();
        let mut out = Vec::with_capacity(total);
        let mut skipped: Vec<(String, String)> =
            ds.skipped.iter().map(|(p, why)| (p.display().to_string(), why.clone())).collect();
        for (c, r) in ds.clips.iter().zip(clips) {
            match r {
                Ok(clip) => out.push(clip),
                Err(why) => skipped.push((c.clip_id.clone(), why)),
            }
        }
        Ok(Self { classes: ds.classes, size, clips: out, skipped })
    }

    /// Adds the clips of `other` (another folder loaded with the same classes and size).
    /// Subject ids keep their meaning across folders: `gen` draws a face from its id alone, so
    /// the same id is the same person, and subject splits keep it on one side.
    pub fn extend(&mut self, other: ClipSet) -> Result<()> {
        if other.classes != self.classes || other.size != self.size {
            return Err(TrainError::Data(format!(
                "the data folders disagree: classes {:?} at {}² against {:?} at {}²",
                self.classes, self.size, other.classes, other.size
            )));
        }
        self.clips.extend(other.clips);
        self.skipped.extend(other.skipped);
        Ok(())
    }

    /// Labels, in clip order.
    pub fn labels(&self) -> Vec<usize> {
        self.clips.iter().map(|c| c.label).collect()
    }

    /// Subjects, in clip order.
    pub fn subjects(&self) -> Vec<Option<String>> {
        self.clips.iter().map(|c| c.subject.clone()).collect()
    }
}

impl Sampling {
    /// Source frames a window covers.
    pub fn span(&self) -> usize {
        (self.frames - 1) * self.stride + 1
    }

    /// The evaluation window's first frame: centred on the apex when the clip records one
    /// (a trimmed clip, like FaceGest's), else centred in the clip.
    pub fn eval_start(&self, clip: &Clip) -> usize {
        let last = clip.frames.len().saturating_sub(self.span());
        match clip.apex {
            Some(a) => ((a - (self.span() as f32 - 1.0) / 2.0).round().max(0.0) as usize).min(last),
            None => last / 2,
        }
    }

    /// A random training window's first frame: any window that holds the apex (with a frame
    /// to spare on each side) when the clip records one, else any window.
    pub fn train_start(&self, clip: &Clip, rng: &mut Rng) -> usize {
        let last = clip.frames.len().saturating_sub(self.span());
        let (lo, hi) = match clip.apex {
            Some(a) => {
                let a = a.round() as isize;
                let lo = (a + 1 - self.span() as isize + 1).max(0) as usize;
                let hi = ((a - 1).max(0) as usize).min(last);
                if lo <= hi { (lo, hi) } else { (0, last) }
            }
            None => (0, last),
        };
        lo + rng.below(hi - lo + 1)
    }

    /// A random window that misses the gesture altogether (a frame of margin each side), if the
    /// clip is long enough to have one: what the stream sees before a gesture starts and after
    /// it ends, which is `neutral`.
    pub fn idle_start(&self, clip: &Clip, rng: &mut Rng) -> Option<usize> {
        let (on, end) = clip.active?;
        let last = clip.frames.len().checked_sub(self.span())?;
        let span = self.span() as f32;
        let free: Vec<usize> = (0..=last).filter(|&s| s as f32 + span + 1.0 <= on || s as f32 >= end + 1.0).collect();
        (!free.is_empty()).then(|| free[rng.below(free.len())])
    }

    /// Writes the window starting at `start` as normalised `[T, 3, S, S]` values into `out`.
    pub fn fill(&self, clip: &Clip, size: usize, start: usize, out: &mut [f32]) {
        let per = 3 * size * size;
        for (t, dst) in out.chunks_exact_mut(per).take(self.frames).enumerate() {
            let i = (start + t * self.stride).min(clip.frames.len() - 1);
            normalise_into(&clip.frames[i], size, dst);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(len: usize, apex: Option<f32>) -> Clip {
        Clip {
            label: 0,
            clip_id: "c".into(),
            subject: None,
            condition: None,
            apex,
            active: None,
            frames: vec![vec![0; 3]; len],
        }
    }

    #[test]
    fn windows_hold_the_apex_and_stay_inside_the_clip() {
        let s = Sampling { frames: 8, stride: 2 };
        assert_eq!(s.span(), 15);
        let mut rng = Rng::new(1);
        for apex in [1.0, 7.5, 12.0, 22.0] {
            let c = clip(24, Some(apex));
            for _ in 0..50 {
                let st = s.train_start(&c, &mut rng);
                assert!(st + s.span() <= 24);
                let a = apex.round() as usize;
                assert!(st < a && a < st + s.span() - 1, "apex {apex} start {st}");
            }
            let e = s.eval_start(&c);
            assert!(e + s.span() <= 24);
        }
        assert_eq!(s.eval_start(&clip(16, None)), 0);
        assert_eq!(s.eval_start(&clip(21, None)), 3);
    }

    #[test]
    fn sets_extend_only_with_the_same_classes_and_size() {
        let set = |classes: &[&str], size, n| ClipSet {
            classes: classes.iter().map(|c| c.to_string()).collect(),
            size,
            clips: vec![clip(16, None); n],
            skipped: vec![],
        };
        let mut a = set(&["neutral", "smile"], 80, 3);
        a.extend(set(&["neutral", "smile"], 80, 2)).unwrap();
        assert_eq!(a.clips.len(), 5);
        let e = a.extend(set(&["neutral", "frown"], 80, 2)).unwrap_err().to_string();
        assert!(e.contains("disagree") && e.contains("frown"), "{e}");
        assert!(a.extend(set(&["neutral", "smile"], 112, 1)).is_err());
        assert_eq!(a.clips.len(), 5, "a refused folder adds nothing");
    }

    #[test]
    fn idle_windows_miss_the_gesture_or_do_not_exist() {
        let s = Sampling { frames: 8, stride: 2 }; // a window spans 15 frames
        let mut rng = Rng::new(5);
        let mut c = clip(32, Some(20.0));
        c.active = Some((17.0, 24.0));
        for _ in 0..50 {
            let start = s.idle_start(&c, &mut rng).expect("room before the onset");
            assert!(start as f32 + 15.0 + 1.0 <= 17.0, "window at {start} overlaps the gesture");
        }
        c.active = Some((2.0, 30.0)); // the gesture fills the clip
        assert_eq!(s.idle_start(&c, &mut rng), None);
        c.active = None; // no timing recorded
        assert_eq!(s.idle_start(&c, &mut rng), None);
    }
}
