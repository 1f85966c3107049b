//! The "try it" round after training: each gesture asked for once more, the frames run through
//! the whole recognizer with the personal model and profile, and for each prompt whether its own
//! gesture fired, and what else did.

use facepilot_data::clip::FPS;
use facepilot_gestures::gesture_id;
use facepilot_vision::{Event, FrameSource, Pipeline, SourceError};

use crate::plan::{Ask, Plan};
use crate::session::{Cue, phase_cue};

/// What one prompt of the round gave.
#[derive(Debug, Clone, PartialEq)]
pub struct TryResult {
    /// The gesture asked for.
    pub gesture: String,
    /// Whether it fired during its hold (or just after).
    pub hit: bool,
    /// Other gestures that fired during the prompt.
    pub others: Vec<String>,
}

/// Runs `plan` (gestures only) on `source` through `pipeline`; `cue` hears the prompts.
/// `next_frame` is the number of the source's next frame (the synthetic actor is told when to
/// act by it), and is moved on.
pub fn try_round(
    source: &mut dyn FrameSource,
    plan: &Plan,
    pipeline: &mut Pipeline,
    next_frame: &mut u64,
    cue: &mut dyn FnMut(Cue),
) -> Result<Vec<TryResult>, SourceError> {
    let mut results = Vec::new();
    let p = plan.pace;
    for (number, prompt) in plan.prompts.iter().enumerate() {
        let Ask::Gesture(g) = &prompt.ask else { continue };
        cue(Cue::Prompt { number: number + 1, of: plan.prompts.len(), prompt: prompt.clone() });
        let frames = (p.seconds(&prompt.ask) * f64::from(FPS)).round() as usize;
        if let Some(actor) = source.actor_mut()
            && let Some(class) = gesture_id(g)
        {
            let onset = *next_frame as f32 + p.ready_s as f32 * FPS + actor.reaction_frames();
            actor.perform(class, onset);
        }
        let mut r = TryResult { gesture: g.clone(), hit: false, others: Vec::new() };
        let mut last_cue = None;
        for k in 0..frames {
            let Some(f) = source.next_frame()? else { return Ok(results) };
            let mut out = pipeline.process(&f);
            pipeline.frame_done(&f, &mut out);
            let t = k as f64 / f64::from(FPS);
            if let Some(c) = phase_cue(&prompt.ask, t, plan)
                && last_cue.as_ref() != Some(&c)
            {
                cue(c.clone());
                last_cue = Some(c);
            }
            cue(Cue::Frame {
                face: out.face.is_some(),
                progress: (number as f64 + t / p.seconds(&prompt.ask)) / plan.prompts.len() as f64,
            });
            for e in out.events {
                if let Event::Gesture { gesture, .. } = e {
                    let in_hold = t >= p.ready_s && t < p.ready_s + p.hold_s + p.release_s;
                    if gesture == *g && in_hold {
                        r.hit = true;
                    } else {
                        r.others.push(gesture);
                    }
                }
            }
            *next_frame = f.index + 1;
        }
        results.push(r);
    }
    Ok(results)
}
