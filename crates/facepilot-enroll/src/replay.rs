//! Synthetic replay: clips of every class the model knows, drawn on the fly for subjects no
//! training set uses, mixed into an enrollment's training so that the gestures the user's
//! session has few of (or none) are not forgotten.

use facepilot_data::clip::ClipSpec;
use facepilot_gestures::CLASSES;
use facepilot_train::Clip;
use rayon::prelude::*;

use crate::cut::CLIP_FRAMES;

/// The first subject id replay draws (ids ≥ 90000 are the demo's and tests' unseen faces; gen's
/// sets stay below 30000).
pub const FIRST_SUBJECT: u64 = 70_000;

/// `subjects` synthetic subjects × every class of `classes` that the renderer draws, at `size`;
/// labels index `classes`.
pub fn replay_clips(classes: &[String], subjects: usize, size: usize, seed: u64) -> Vec<Clip> {
    let jobs: Vec<(usize, usize, u64)> = (0..subjects as u64)
        .flat_map(|s| {
            classes.iter().enumerate().filter_map(move |(label, name)| {
                let class = CLASSES.iter().position(|c| c == name)?;
                Some((label, class, FIRST_SUBJECT + seed % 1000 * 16 + s))
            })
        })
        .collect();
    jobs.par_iter()
        .map(|&(label, class, subject)| {
            let spec = ClipSpec::new(class, subject, CLIP_FRAMES, seed, 0);
            Clip {
                label,
                clip_id: format!("replay_s{subject}_{}", CLASSES[class]),
                subject: Some(subject.to_string()),
                condition: Some(spec.condition.clone()),
                apex: Some(spec.timing.apex()),
                active: None,
                frames: (0..CLIP_FRAMES).map(|t| spec.render(t, size)).collect(),
            }
        })
        .collect()
}
