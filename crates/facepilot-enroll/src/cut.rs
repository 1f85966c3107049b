//! Training clips from a recorded session: each gesture span's clip is centred on its apex —
//! the frame whose features (the recognizer's own, per frame) are farthest from the resting
//! face's — and the neutral spans (rest, talk, looking around, between prompts, `other`) are cut
//! into overlapping clips. One repetition of each gesture, and a share of the neutral clips, are
//! held out to stop training and to report on.

use facepilot_gestures::normalise_into;
use facepilot_model::Gba;
use facepilot_model::engine::FrameEngine;
use facepilot_train::Clip;
use facepilot_vision::labels::{Label, Labels};
use rayon::prelude::*;

/// Frames of a cut clip: a window (15 frames at the shipped sampling) with room to move.
pub const CLIP_FRAMES: usize = 24;
/// Frames between two neutral clips' starts.
pub const NEUTRAL_STEP: usize = 20;
/// Every this many neutral clips, one is held out.
pub const NEUTRAL_HOLDOUT_EVERY: usize = 5;

/// The time-stretched copies of each gesture clip: source frames per clip frame (below 1: slower
/// than recorded, the gesture lasts longer; above: faster). Three repetitions show a gesture at
/// three lengths only; a short blink and a held wink are told apart by the wink's raised cheek,
/// not by how long the eye stays shut, so the model must see a blink held longer too. Measured
/// beside it (`docs/enroll.md`): the slower two alone lost one face's puff on the course, a
/// 1.5× copy more made another face's rest fire `puff_cheeks`.
pub const STRETCHES: [f32; 3] = [0.6, 0.8, 1.25];

/// How far the stretched copies of a gesture's clip are rolled (radians), the first one way, the
/// second the other, the rest not at all, when [`cut`] is asked to: a user enrols sitting
/// upright and then smiles with the head rolling. Not `head_tilt`'s own clips, whose roll is
/// the gesture; under its synthetic roll (0.35).
pub const ROLL: f32 = 0.2;
const ROLL_SIGNS: [f32; 3] = [1.0, -1.0, 0.0];

/// A personal clip and whether it is held out.
#[derive(Debug, Clone)]
pub struct Cut {
    /// The clip (label: index into the classes given to [`cut`]).
    pub clip: Clip,
    /// Held out for validation and the report.
    pub held_out: bool,
    /// The repetition of its gesture (0-based), `None` for neutral clips.
    pub rep: Option<usize>,
    /// A time-stretched copy of the repetition's clip ([`STRETCHES`]), perhaps rolled
    /// ([`ROLL`]): trained on, never validated on.
    pub stretched: bool,
    /// Where in the session (s) a gesture clip's apex was found: the frame it is centred on.
    pub apex_s: Option<f64>,
}

/// Why a session cannot be cut into clips.
#[derive(Debug, thiserror::Error)]
pub enum CutError {
    /// No labelled span has a face.
    #[error("no labelled frame has a face: nothing to learn from")]
    NoFaces,
    /// A span lies past the end of the recording.
    #[error("the label {label} at {start_s}–{end_s} s lies past the recording's end ({end_of_recording_s:.2} s)")]
    PastTheEnd {
        /// Its label.
        label: String,
        /// Start, s.
        start_s: f64,
        /// End, s.
        end_s: f64,
        /// The recording's length, s.
        end_of_recording_s: f64,
    },
    /// No neutral frame to measure change from.
    #[error("no neutral (or `other`) span with a face: the resting face is needed to find each gesture's apex")]
    NoRest,
}

/// The class a label teaches: a gesture, or `neutral` for `neutral` and `other`; `None` for no face.
pub(crate) fn taught(label: &Label) -> Option<&str> {
    match label {
        Label::Class(c) => Some(c),
        Label::Other => Some("neutral"),
        Label::NoFace => None,
    }
}

/// A clip of `crops[start..start + CLIP_FRAMES]`; `None` when the stretch has no face at all.
fn clip_at(crops: &[Option<Vec<u8>>], start: usize, label: usize, id: String, apex: Option<f32>) -> Option<Clip> {
    let end = (start + CLIP_FRAMES).min(crops.len());
    clip_of(crops, &(start..end).collect::<Vec<_>>(), label, id, apex)
}

/// A clip of [`CLIP_FRAMES`] frames centred on `apex`, played at `rate` source frames per
/// frame; `None` when the stretch has no face at all.
fn stretched_at(crops: &[Option<Vec<u8>>], apex: usize, rate: f32, label: usize, id: String) -> Option<Clip> {
    let mid = CLIP_FRAMES / 2;
    let last = crops.len().checked_sub(1)?;
    let source: Vec<usize> = (0..CLIP_FRAMES)
        .map(|j| (apex as f32 + (j as f32 - mid as f32) * rate).round().clamp(0.0, last as f32) as usize)
        .collect();
    clip_of(crops, &source, label, id, Some(mid as f32))
}

/// `clip`'s frames (`size × size` RGB) rotated by `angle` radians about their centre, bilinear,
/// the edges clamped: a head rolled in an upright crop, as the face front end gives it.
fn rolled(mut clip: Clip, size: usize, angle: f32) -> Clip {
    let (sn, cs) = angle.sin_cos();
    let c = (size as f32 - 1.0) / 2.0;
    let last = size as f32 - 1.0;
    for frame in clip.frames.iter_mut().filter(|f| f.len() == size * size * 3) {
        let src = frame.clone();
        for y in 0..size {
            for x in 0..size {
                // The source point that lands here.
                let (dx, dy) = (x as f32 - c, y as f32 - c);
                let sx = (cs * dx + sn * dy + c).clamp(0.0, last);
                let sy = (-sn * dx + cs * dy + c).clamp(0.0, last);
                let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(size - 1), (y0 + 1).min(size - 1));
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                for ch in 0..3 {
                    let at = |xx: usize, yy: usize| src[(yy * size + xx) * 3 + ch] as f32;
                    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                    frame[(y * size + x) * 3 + ch] = (top * (1.0 - fy) + bottom * fy).round() as u8;
                }
            }
        }
    }
    clip
}

/// A clip of the frames `source` (ascending indices into `crops`), a frame without a face filled
/// by its nearest neighbour with one between the first and the last; `None` when none has a face.
fn clip_of(crops: &[Option<Vec<u8>>], source: &[usize], label: usize, id: String, apex: Option<f32>) -> Option<Clip> {
    let (&first, &last) = (source.first()?, source.last()?);
    let have: Vec<usize> = (first..=last).filter(|&i| crops[i].is_some()).collect();
    if have.is_empty() {
        return None;
    }
    let frames = source
        .iter()
        .map(|&i| {
            let j = *have.iter().min_by_key(|&&j| j.abs_diff(i)).unwrap_or(&i);
            crops[j].clone().unwrap_or_default()
        })
        .collect();
    Some(Clip { label, clip_id: id, subject: Some("user".into()), condition: None, apex, active: None, frames })
}

/// Frames at a gesture span's start where its apex is not looked for: nobody answers a prompt
/// within a quarter of a second (the synthetic actor takes 0.3–0.8 s), and what the face does
/// then is the end of whatever came before. Measured: 82011's third puff was found 0.07 s into
/// its prompt, a clip of its rest labelled a puff (every other repetition 0.5–1.2 s in).
const REACTION_FRAMES: usize = 8;

/// The frame of `lo..hi` (with a face) whose features are farthest from `rest`, after a
/// three-frame mean, past the span's first [`REACTION_FRAMES`] (a quarter of a short span's).
fn apex_of(features: &[Option<Vec<f32>>], rest: &[f32], lo: usize, hi: usize) -> Option<usize> {
    let lo = lo + REACTION_FRAMES.min(hi.saturating_sub(lo) / 4);
    let dist: Vec<Option<f32>> = (lo..hi)
        .map(|i| features[i].as_ref().map(|f| f.iter().zip(rest).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt()))
        .collect();
    (0..dist.len())
        .filter(|&k| dist[k].is_some())
        .map(|k| {
            let near: Vec<f32> = dist[k.saturating_sub(1)..(k + 2).min(dist.len())].iter().flatten().copied().collect();
            (k, near.iter().sum::<f32>() / near.len() as f32)
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| lo + k)
}

/// Cuts the session's clips; `classes` are the model's (labels must be among them, `other`
/// or `none`), `net` gives the per-frame features that find each gesture's apex; each gesture
/// clip also comes as a copy at each of `stretches`' paces ([`STRETCHES`], or none), the first
/// two rolled by ±`roll` radians ([`ROLL`], or 0: upright).
pub fn cut(
    crops: &[Option<Vec<u8>>],
    size: usize,
    labels: &Labels,
    classes: &[String],
    net: &Gba,
    stretches: &[f32],
    roll: f32,
) -> Result<Vec<Cut>, CutError> {
    let fps = f64::from(facepilot_data::clip::FPS);
    let end_of_recording_s = crops.len() as f64 / fps;
    if let Some(s) = labels.spans.iter().find(|s| s.start_s >= end_of_recording_s - 1e-6) {
        return Err(CutError::PastTheEnd {
            label: s.label.to_string(),
            start_s: s.start_s,
            end_s: s.end_s,
            end_of_recording_s,
        });
    }
    let frame_range =
        |a: f64, b: f64| ((a * fps).round() as usize).min(crops.len())..((b * fps).round() as usize).min(crops.len());
    let neutral = classes.iter().position(|c| c == "neutral");
    // Features of every labelled frame with a face.
    let mut wanted = vec![false; crops.len()];
    for s in &labels.spans {
        if taught(&s.label).is_some() {
            frame_range(s.start_s, s.end_s).for_each(|i| wanted[i] = true);
        }
    }
    let engine = FrameEngine::new(net);
    let features: Vec<Option<Vec<f32>>> = crops
        .par_iter()
        .zip(&wanted)
        .map_init(
            || vec![0.0f32; 3 * size * size],
            |buf, (c, &w)| {
                let c = c.as_ref().filter(|_| w)?;
                normalise_into(c, size, buf);
                Some(engine.frame(buf, size))
            },
        )
        .collect();
    if features.iter().all(Option::is_none) {
        return Err(CutError::NoFaces);
    }
    // The resting face: the mean feature of the neutral frames.
    let mut rest: Vec<f32> = Vec::new();
    let mut n_rest = 0usize;
    for s in labels.spans.iter().filter(|s| taught(&s.label) == Some("neutral")) {
        for f in frame_range(s.start_s, s.end_s).filter_map(|i| features[i].as_ref()) {
            if rest.is_empty() {
                rest = vec![0.0; f.len()];
            }
            rest.iter_mut().zip(f).for_each(|(r, v)| *r += v);
            n_rest += 1;
        }
    }
    if n_rest == 0 {
        return Err(CutError::NoRest);
    }
    rest.iter_mut().for_each(|r| *r /= n_rest as f32);

    let mut reps_of: std::collections::HashMap<String, usize> = Default::default();
    let mut out = Vec::new();
    let mut neutral_clips = 0usize;
    for s in &labels.spans {
        let Some(name) = taught(&s.label) else { continue };
        let Some(label) = classes.iter().position(|c| c == name) else { continue };
        let r = frame_range(s.start_s, s.end_s);
        if Some(label) == neutral {
            let mut start = r.start;
            while start + CLIP_FRAMES / 2 < r.end {
                // A short span still gives a clip, filled from its own frames' ends.
                let from = start.min(r.end.saturating_sub(CLIP_FRAMES).max(r.start));
                let slice: Vec<Option<Vec<u8>>> =
                    (from..from + CLIP_FRAMES).map(|i| if i < r.end { crops[i].clone() } else { None }).collect();
                if let Some(clip) = clip_at(&slice, 0, label, format!("neutral_{:.2}s", from as f64 / fps), None) {
                    out.push(Cut {
                        clip,
                        held_out: neutral_clips % NEUTRAL_HOLDOUT_EVERY == NEUTRAL_HOLDOUT_EVERY - 1,
                        rep: None,
                        stretched: false,
                        apex_s: None,
                    });
                    neutral_clips += 1;
                }
                start += NEUTRAL_STEP;
            }
            continue;
        }
        let Some(apex) = apex_of(&features, &rest, r.start, r.end) else { continue };
        let start = apex.saturating_sub(CLIP_FRAMES / 2).min(crops.len().saturating_sub(CLIP_FRAMES));
        let rep = reps_of.entry(name.to_string()).or_default();
        let id = format!("{name}_{}", *rep + 1);
        let apex_s = Some(apex as f64 / fps);
        if let Some(clip) = clip_at(crops, start, label, id.clone(), Some((apex - start) as f32)) {
            out.push(Cut { clip, held_out: false, rep: Some(*rep), stretched: false, apex_s });
            for (k, &rate) in stretches.iter().enumerate() {
                if let Some(clip) = stretched_at(crops, apex, rate, label, format!("{id}_x{rate}")) {
                    let angle = if name == "head_tilt" { 0.0 } else { roll * ROLL_SIGNS[k % ROLL_SIGNS.len()] };
                    let clip = if angle == 0.0 { clip } else { rolled(clip, size, angle) };
                    out.push(Cut { clip, held_out: false, rep: Some(*rep), stretched: true, apex_s });
                }
            }
            *rep += 1;
        }
    }
    // Hold out each gesture's last repetition, when it has more than one.
    for c in out.iter_mut() {
        if let Some(rep) = c.rep {
            let name = &classes[c.clip.label];
            c.held_out = reps_of[name] > 1 && rep + 1 == reps_of[name];
        }
    }
    if out.is_empty() {
        return Err(CutError::NoFaces);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Crops whose one byte is their frame index; `None` where listed.
    fn crops(n: usize, faceless: &[usize]) -> Vec<Option<Vec<u8>>> {
        (0..n).map(|i| (!faceless.contains(&i)).then(|| vec![i as u8])).collect()
    }

    #[test]
    fn the_apex_is_not_looked_for_before_anyone_could_answer_the_prompt() {
        // A span of 60 frames: the end of the gesture before it in its first frames (farther
        // from rest than anything), the prompted one held from frame 30.
        let change = |i: usize| match i {
            0..=2 => 9.0,
            30..=50 => 5.0 + (i as f32 - 40.0).abs() * -0.1,
            _ => 0.0,
        };
        let features: Vec<Option<Vec<f32>>> = (0..60).map(|i| Some(vec![change(i)])).collect();
        assert_eq!(apex_of(&features, &[0.0], 0, 60), Some(40));
        // A short span keeps three quarters of its frames: its first 3 of 12 are skipped.
        let blink = |at: usize| -> Vec<Option<Vec<f32>>> {
            (0..12usize)
                .map(|i| {
                    Some(vec![if i == 0 {
                        9.0
                    } else if i.abs_diff(at) <= 1 {
                        4.0
                    } else {
                        0.0
                    }])
                })
                .collect()
        };
        assert_eq!(apex_of(&blink(5), &[0.0], 0, 12), Some(5));
        assert_eq!(apex_of(&blink(4), &[0.0], 0, 12), Some(4), "its fourth frame is looked at");
    }

    #[test]
    fn a_stretched_clip_plays_around_the_apex_at_its_rate() {
        let c = crops(100, &[]);
        let slow = stretched_at(&c, 50, 0.5, 3, "x".into()).expect("faces");
        let fast = stretched_at(&c, 50, 1.5, 3, "x".into()).expect("faces");
        let at = |clip: &Clip, j: usize| clip.frames[j][0] as usize;
        assert_eq!((slow.frames.len(), slow.apex, slow.label), (CLIP_FRAMES, Some(12.0), 3));
        assert_eq!((at(&slow, 12), at(&fast, 12)), (50, 50), "the apex stays in the middle");
        assert_eq!((at(&slow, 0), at(&slow, 23)), (44, 56), "half speed: 12 source frames");
        assert_eq!((at(&fast, 0), at(&fast, 23)), (32, 67), "1.5×: 35 source frames");
    }

    #[test]
    fn a_rolled_clip_turns_about_the_centre() {
        let size = 9;
        // One bright pixel right of the centre; rolled a quarter turn it sits below it (image y
        // down), and the centre stays where it is.
        let mut frame = vec![0u8; size * size * 3];
        frame[(4 * size + 7) * 3] = 200;
        frame[(4 * size + 4) * 3 + 1] = 100;
        let clip = Clip {
            label: 0,
            clip_id: "x".into(),
            subject: None,
            condition: None,
            apex: None,
            active: None,
            frames: vec![frame],
        };
        let r = rolled(clip, size, std::f32::consts::FRAC_PI_2);
        let f = &r.frames[0];
        assert_eq!(f[(7 * size + 4) * 3], 200, "right of centre → below it");
        assert_eq!(f[(4 * size + 7) * 3], 0);
        assert_eq!(f[(4 * size + 4) * 3 + 1], 100, "the centre stays");
    }

    #[test]
    fn a_stretched_clip_fills_faceless_frames_and_stays_inside_the_recording() {
        let c = crops(20, &[10, 11]);
        let clip = stretched_at(&c, 10, 1.5, 0, "x".into()).expect("faces");
        let at = |j: usize| clip.frames[j][0] as usize;
        assert!(at(12) == 9 || at(12) == 12, "the apex frame had no face: its nearest with one, got {}", at(12));
        assert_eq!((at(0), at(23)), (0, 19), "clamped to the recording");
        assert!(stretched_at(&crops(20, &(0..20).collect::<Vec<_>>()), 10, 1.0, 0, "x".into()).is_none());
    }
}
