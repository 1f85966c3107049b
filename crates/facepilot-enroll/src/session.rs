//! Recording a session: the prompts of a [`Plan`] shown one by one while a frame source runs,
//! the face found and cropped in every frame as the live loop crops it, a prompt whose face was
//! lost asked again, the frames kept as an MCAP recording and the prompts' spans as a labels file.
//! The synthetic actor follows the prompts like a person, after a reaction delay of its own.

use std::path::Path;

use facepilot_data::clip::FPS;
use facepilot_gestures::{crop_resize, gesture_id};
use facepilot_vision::face::{FaceBox, FaceFinder};
use facepilot_vision::labels::{Label, Labels, Span};
use facepilot_vision::monitor::LiveFrame;
use facepilot_vision::recorder::{ImageFormat, SessionRecorder};
use facepilot_vision::{FrameSource, Monitor, SourceError};

use crate::plan::{Ask, Plan, Prompt};

/// The share of a gesture's hold (or a resting prompt) that may go without a face before the
/// prompt is asked again.
pub const LOST_SHARE: f64 = 0.1;
/// Times a prompt is asked again before it is given up.
pub const MAX_REPEATS: usize = 3;

/// What a session recorded: each frame's face crop (or none), its labels.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// Per frame, the model's crop of the tracked face (`size × size` RGB), `None` without one.
    pub crops: Vec<Option<Vec<u8>>>,
    /// Crop side.
    pub size: usize,
    /// The spans of the prompts that were done, seconds from the first frame at 30 FPS.
    pub labels: Labels,
    /// Prompts asked again because the face was lost.
    pub repeated: usize,
    /// Prompts given up after [`MAX_REPEATS`] tries.
    pub given_up: Vec<String>,
}

impl Recorded {
    /// Frames with a face.
    pub fn faces(&self) -> usize {
        self.crops.iter().filter(|c| c.is_some()).count()
    }
}

/// What the session tells its user as it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum Cue {
    /// A prompt starts: its number (1-based, counting repeats), the plan's length, the prompt.
    Prompt { number: usize, of: usize, prompt: Prompt },
    /// Seconds left of a gesture's countdown.
    Countdown(u32),
    /// The gesture now.
    Now,
    /// Relax.
    Relax,
    /// The face was lost during the prompt: it is asked again.
    Again,
    /// Every frame, whether a face is in it, and the session's progress (0–1).
    Frame { face: bool, progress: f64 },
}

/// Whether each frame belongs to the part of a prompt that teaches its class.
fn counts(ask: &Ask, t: f64, plan: &Plan) -> bool {
    match ask {
        Ask::Gesture(_) => t >= plan.pace.ready_s && t < plan.pace.ready_s + plan.pace.hold_s,
        _ => true,
    }
}

/// The labelled spans of a prompt done at `start_s`.
fn prompt_spans(prompt: &Prompt, start_s: f64, plan: &Plan) -> Vec<Span> {
    let p = &plan.pace;
    let span = |a: f64, b: f64, label: &str| Span {
        start_s: round_ms(start_s + a),
        end_s: round_ms(start_s + b),
        label: Label::Class(label.into()),
    };
    match &prompt.ask {
        Ask::Gesture(g) => {
            let end = p.ready_s + p.hold_s + p.release_s;
            vec![span(0.0, p.ready_s, "neutral"), span(p.ready_s, end, g), span(end, p.seconds(&prompt.ask), "neutral")]
        }
        ask => vec![span(0.0, p.seconds(ask), "neutral")],
    }
}

fn round_ms(t: f64) -> f64 {
    (t * 1000.0).round() / 1000.0
}

/// A session being recorded: the frames so far (their crops, the recording), the spans done.
pub struct Session {
    finder: FaceFinder,
    recording: Option<SessionRecorder>,
    size: usize,
    crops: Vec<Option<Vec<u8>>>,
    spans: Vec<Span>,
    repeated: usize,
    given_up: Vec<String>,
    /// The number of the source's next frame (the actor is told when to act by it).
    pub next_frame: u64,
    /// A window's view of the session: the frame, the face box, the prompt, the progress.
    monitor: Option<Monitor>,
}

impl Session {
    /// A session cropping faces to `size`, recording its frames to `recording` (MCAP, what
    /// `replay:` plays) when given.
    pub fn new(size: usize, recording: Option<&Path>) -> Result<Self, SourceError> {
        let recording = recording.map(|p| SessionRecorder::create(p, &[], ImageFormat::Png)).transpose()?;
        Ok(Self {
            finder: FaceFinder::new(300).map_err(|message| SourceError::Io { path: "blazeface".into(), message })?,
            recording,
            size,
            crops: Vec::new(),
            spans: Vec::new(),
            repeated: 0,
            given_up: Vec::new(),
            next_frame: 0,
            monitor: None,
        })
    }

    /// Shows the session in `monitor` too (a window reads it).
    pub fn with_monitor(mut self, monitor: Monitor) -> Self {
        self.monitor = Some(monitor);
        self
    }

    /// Runs `plan` on `source` after what was recorded already; `cue` hears each prompt,
    /// countdown and frame. Ends when the plan is done (an error if the source ends first).
    pub fn run(
        &mut self,
        source: &mut dyn FrameSource,
        plan: &Plan,
        cue: &mut dyn FnMut(Cue),
    ) -> Result<(), SourceError> {
        let mut queue: std::collections::VecDeque<(Prompt, usize)> =
            plan.prompts.iter().map(|p| (p.clone(), 0)).collect();
        let total_s = plan.seconds();
        let (mut repeated, mut number) = (0usize, 0usize);
        let mut done_s = 0.0;
        while let Some((prompt, tries)) = queue.pop_front() {
            number += 1;
            cue(Cue::Prompt { number, of: plan.prompts.len() + repeated, prompt: prompt.clone() });
            let start_s = self.crops.len() as f64 / f64::from(FPS);
            let frames = (plan.pace.seconds(&prompt.ask) * f64::from(FPS)).round() as usize;
            // The actor does as it is told, after its own reaction time.
            if let Some(actor) = source.actor_mut() {
                let (f0, n) = (self.next_frame as f32, frames as f32);
                match &prompt.ask {
                    Ask::Rest => {}
                    Ask::Talk => actor.talk_now(f0, n),
                    Ask::LookAround => actor.look_around(f0, n),
                    Ask::Gesture(g) => {
                        if let Some(class) = gesture_id(g) {
                            let onset = f0 + (plan.pace.ready_s as f32) * FPS + actor.reaction_frames();
                            actor.perform(class, onset);
                        }
                    }
                }
            }
            let (mut counted, mut lost) = (0usize, 0usize);
            let mut last_cue = None;
            for k in 0..frames {
                let Some(f) = source.next_frame()? else {
                    return Err(SourceError::Io {
                        path: source.describe().into(),
                        message: format!(
                            "the source ended {:.1} s into the session, before its {} prompts were done",
                            self.crops.len() as f64 / f64::from(FPS),
                            plan.prompts.len()
                        ),
                    });
                };
                if let Some(r) = self.recording.as_mut() {
                    r.frame(&f)?;
                }
                let found = self.finder.find(&f.rgb, f.width, f.height, f.captured_at_us);
                let crop = found.map(|d| crop_resize(&f.rgb, f.width, f.height, d.crop, self.size));
                let t = k as f64 / f64::from(FPS);
                if let Some(m) = &self.monitor {
                    let mut m = m.lock();
                    m.face = found.map(|d| FaceBox::of(d.crop));
                    m.prompt = Some(prompt_text(&prompt, t, plan));
                    m.progress = Some(((done_s + t) / total_s).min(1.0) as f32);
                    let frame = LiveFrame { index: f.index, width: f.width, height: f.height, rgb: f.rgb.clone() };
                    m.on_frame(frame, f.captured_at_us, 0);
                }
                if counts(&prompt.ask, t, plan) {
                    counted += 1;
                    lost += usize::from(crop.is_none());
                }
                if let Some(c) = phase_cue(&prompt.ask, t, plan)
                    && last_cue.as_ref() != Some(&c)
                {
                    cue(c.clone());
                    last_cue = Some(c);
                }
                cue(Cue::Frame { face: crop.is_some(), progress: ((done_s + t) / total_s).min(1.0) });
                self.crops.push(crop);
                self.next_frame = f.index + 1;
            }
            if lost as f64 > LOST_SHARE * counted as f64 {
                if tries + 1 < MAX_REPEATS {
                    cue(Cue::Again);
                    repeated += 1;
                    queue.push_front((prompt, tries + 1));
                } else {
                    self.given_up.push(format!("{} (round {})", prompt.ask.class(), prompt.rep + 1));
                }
                continue;
            }
            done_s += plan.pace.seconds(&prompt.ask);
            self.spans.extend(prompt_spans(&prompt, start_s, plan));
        }
        self.repeated += repeated;
        Ok(())
    }

    /// Each frame's crop so far (`None`: no face).
    pub fn crops(&self) -> &[Option<Vec<u8>>] {
        &self.crops
    }

    /// Frames with a face so far.
    pub fn faces(&self) -> usize {
        self.crops.iter().filter(|c| c.is_some()).count()
    }

    /// Prompts asked again so far, and those given up.
    pub fn repeats(&self) -> (usize, &[String]) {
        (self.repeated, &self.given_up)
    }

    /// The labels of the prompts done so far.
    pub fn labels(&self) -> Labels {
        Labels { spans: self.spans.clone() }
    }

    /// Ends the session (the recording is closed).
    pub fn finish(self) -> Result<Recorded, SourceError> {
        if let Some(r) = self.recording {
            r.finish()?;
        }
        Ok(Recorded {
            crops: self.crops,
            size: self.size,
            labels: Labels { spans: self.spans },
            repeated: self.repeated,
            given_up: self.given_up,
        })
    }
}

/// What a prompt says `t` seconds in, for a window.
fn prompt_text(prompt: &Prompt, t: f64, plan: &Plan) -> String {
    match (&prompt.ask, phase_cue(&prompt.ask, t, plan)) {
        (Ask::Gesture(g), Some(Cue::Countdown(s))) => format!("{} in {s}…", g.replace('_', " ")),
        (Ask::Gesture(g), Some(Cue::Now)) => format!("{} NOW, and hold it", g.replace('_', " ").to_uppercase()),
        (Ask::Gesture(_), _) => "relax".into(),
        (ask, _) => ask.instruction(),
    }
}

/// The countdown, "now" or "relax" cue of a gesture prompt `t` seconds in.
pub fn phase_cue(ask: &Ask, t: f64, plan: &Plan) -> Option<Cue> {
    let Ask::Gesture(_) = ask else { return None };
    let p = &plan.pace;
    Some(if t < p.ready_s {
        Cue::Countdown((p.ready_s - t).ceil() as u32)
    } else if t < p.ready_s + p.hold_s {
        Cue::Now
    } else {
        Cue::Relax
    })
}

/// Runs `plan` on `source` as a session of its own: every frame's face cropped to `size`, recorded
/// to `recording` when given (see [`Session::run`]).
pub fn record(
    source: &mut dyn FrameSource,
    plan: &Plan,
    size: usize,
    recording: Option<&Path>,
    cue: &mut dyn FnMut(Cue),
) -> Result<Recorded, SourceError> {
    let mut session = Session::new(size, recording)?;
    session.run(source, plan, cue)?;
    session.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::Pace;

    #[test]
    fn a_gesture_prompt_is_neutral_then_the_gesture_then_neutral() {
        let plan = Plan::new(&["smile".to_string()], 1, Pace::default());
        let spans = prompt_spans(&plan.prompts[3], 13.0, &plan);
        let text = Labels { spans }.to_text();
        assert_eq!(text, "# start_s end_s label\n13 14 neutral\n14 16 smile\n16 16.5 neutral\n");
        let names: Vec<String> = facepilot_gestures::CLASSES.iter().map(|s| s.to_string()).collect();
        assert_eq!(Labels::parse(&text, &names, "t").unwrap().to_text(), text, "round trip");
    }
}
