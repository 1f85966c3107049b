//! A clip: a subject performing one gesture (or neutral behaviour) over time, at 30 FPS,
//! with random onset, speed, duration, intensity and head motion.

use serde::Serialize;

use crate::face::{Expression, Hand, Identity};
use crate::render::{Lighting, Scene};
use crate::rng::Rng;
use facepilot_gestures::CLASSES;

/// Frames per second of every clip.
pub const FPS: f32 = 30.0;

/// When a gesture happens within a clip, in frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    /// First frame of the rise.
    pub onset: f32,
    /// Frames from onset to full intensity.
    pub rise: f32,
    /// Frames held at full intensity (the apex is the middle of the hold).
    pub hold: f32,
    /// Frames from full intensity back to rest.
    pub fall: f32,
    /// Peak intensity, 0–1.
    pub intensity: f32,
}

impl Timing {
    /// The gesture's strength at frame `t`, 0–1.
    pub fn envelope(&self, t: f32) -> f32 {
        let x = t - self.onset;
        let e = if x < 0.0 {
            0.0
        } else if x < self.rise {
            x / self.rise
        } else if x < self.rise + self.hold {
            1.0
        } else if x < self.rise + self.hold + self.fall {
            1.0 - (x - self.rise - self.hold) / self.fall
        } else {
            0.0
        };
        self.intensity * e * e * (3.0 - 2.0 * e)
    }

    /// The apex frame.
    pub fn apex(&self) -> f32 {
        self.onset + self.rise + self.hold / 2.0
    }
}

/// Everything about one generated clip.
#[derive(Debug, Clone, Serialize)]
pub struct ClipSpec {
    /// Class id.
    pub class: usize,
    /// Subject seed.
    pub subject: u64,
    /// Frames.
    pub frames: usize,
    /// The gesture's timing (for `neutral`, of its blink or talking, if any).
    pub timing: Timing,
    /// The clip's light.
    pub lighting: Lighting,
    /// Lighting condition label.
    pub condition: String,
    #[serde(skip)]
    pub(crate) scene: Scene,
    #[serde(skip)]
    seed: u64,
    #[serde(skip)]
    behaviour: Neutral,
}

/// What a "neutral" face does meanwhile: blinks, talks, moves a little.
#[derive(Debug, Clone, Copy, Default)]
struct Neutral {
    blink_at: Option<f32>,
    talk: f32,
    talk_rate: f32,
    drift: (f32, f32, f32, f32),
    /// A hand held over the mouth and nose (some resting clips), drifting a little.
    hand: Option<Hand>,
    /// How far a smile opens into a laugh (some smile clips): the jaw drops and both rows of
    /// teeth show, as in a real broad smile.
    laugh: f32,
    /// Distress (some resting clips): eyes squeezed shut, brows drawn down, mouth corners down,
    /// as in crying; unlike a frown, the eyes are shut. 0 for none.
    distress: f32,
}

/// Frames a gesture typically lasts at full intensity: a blink is brief (~100 ms), a wink is
/// held about half a second, the rest in between.
pub(crate) fn hold_frames(class: &str, r: &mut Rng) -> f32 {
    match class {
        "blink_left" | "blink_right" => r.range(1.0, 3.0),
        "wink" => r.range(12.0, 18.0),
        // Held shut for a second or so: longer than any blink, so it is not one.
        "eyes_closed" => r.range(30.0, 40.0),
        _ => r.range(5.0, 12.0),
    }
}

impl ClipSpec {
    /// Draws clip `index` of `class` for `subject` (all randomness from `seed`).
    pub fn new(class: usize, subject: u64, frames: usize, seed: u64, index: u64) -> Self {
        let mut r = Rng::derive(seed, subject.wrapping_mul(31) + class as u64, index);
        let scene = Scene::new(Identity::new(subject), &mut r);
        let name = CLASSES[class];
        let frames_f = frames as f32;
        let speed = r.range(0.7, 1.4);
        let rise = (r.range(2.0, 4.0) / speed).max(1.0);
        let fall = (r.range(2.0, 5.0) / speed).max(1.0);
        let hold = (hold_frames(name, &mut r) / speed).min(frames_f - rise - fall - 1.0).max(1.0);
        let span = rise + hold + fall;
        let onset = r.range(0.0, (frames_f - span).max(0.5) * 0.8);
        let timing = Timing { onset, rise, hold, fall, intensity: r.range(0.75, 1.0) };
        let mut behaviour = Neutral {
            blink_at: (name == "neutral" && r.chance(0.6)).then(|| r.range(0.0, frames_f - 3.0)),
            talk: if name == "neutral" && r.chance(0.6) { r.range(0.08, 0.3) } else { 0.0 },
            talk_rate: r.range(0.5, 1.3),
            drift: (
                r.range(-1.0, 1.0),
                r.range(-1.0, 1.0),
                r.range(0.0, std::f32::consts::TAU),
                r.range(0.0, std::f32::consts::TAU),
            ),
            hand: None,
            laugh: 0.0,
            distress: 0.0,
        };
        // Drawn after everything above, so that the rest of each clip stays as it was.
        if name == "neutral" && r.chance(0.3) {
            let skin = scene.identity.skin;
            let k = r.range(0.85, 1.15);
            behaviour.hand = Some(Hand {
                u: r.range(-0.25, 0.25),
                v: r.range(0.45, 0.85),
                angle: r.range(-0.7, 0.7),
                size: r.range(0.7, 1.0),
                tone: skin.map(|c| (c * k).min(1.0)),
            });
        }
        if name == "smile" && r.chance(0.5) {
            behaviour.laugh = r.range(0.3, 0.8);
        }
        if name == "neutral" && r.chance(0.2) {
            behaviour.distress = r.range(0.5, 1.0);
        }
        let lighting = scene.lighting;
        Self { class, subject, frames, timing, condition: lighting.condition(), lighting, scene, seed, behaviour }
    }

    /// The expression at frame `t`.
    pub fn expression(&self, t: usize) -> Expression {
        let tf = t as f32;
        let g = self.timing.envelope(tf);
        let b = &self.behaviour;
        let mut e = Expression::neutral();
        // Small head motion in every clip.
        e.yaw = 0.25 * (b.drift.0 * (tf * 0.11 + b.drift.2).sin());
        e.pitch = 0.2 * (b.drift.1 * (tf * 0.09 + b.drift.3).sin());
        e.roll = 0.04 * (tf * 0.07 + b.drift.2).sin() * b.drift.1;
        match CLASSES[self.class] {
            "neutral" => {
                if let Some(at) = b.blink_at {
                    let d = (tf - at - 1.0).abs();
                    let closed = (1.0 - d / 1.5).max(0.0);
                    e.eye_open = [1.0 - closed, 1.0 - closed]; // both eyes: never a gesture
                }
                if b.talk > 0.0 {
                    e.mouth_open = b.talk * (0.5 + 0.5 * (tf * b.talk_rate * 1.9).sin()).powi(2);
                }
            }
            name => apply_gesture(&mut e, name, g, if self.subject.is_multiple_of(2) { 1.0 } else { -1.0 }),
        }
        if let Some(h) = b.hand {
            e.hand =
                Some(Hand { u: h.u + 0.03 * (tf * 0.08 + b.drift.2).sin(), v: h.v + 0.03 * (tf * 0.06).sin(), ..h });
        }
        if b.distress > 0.0 {
            // Waves of it over the clip, never quite letting go.
            let k = b.distress * (0.75 + 0.25 * (tf * 0.15 + b.drift.3).sin());
            e.eye_open = [1.0 - 0.85 * k, 1.0 - 0.85 * k];
            e.brow_lower = 0.7 * k;
            e.smile = -0.5 * k;
            // The grimace of a real cry: the lips part on the upper teeth, in sobs. With the
            // eyes squeezed shut and teeth showing it looks like a laugh; its drawn brows and
            // turned-down corners are what tell it from one.
            e.mouth_open = e.mouth_open.max(0.3 * k * (0.5 + 0.5 * (tf * 0.21 + b.drift.2).sin()));
        }
        if b.laugh > 0.0 {
            e.mouth_open = b.laugh * g;
            e.cheek_raise = [0.6 * g, 0.6 * g];
        }
        e
    }

    /// Renders frame `t` as RGB bytes, `size × size`.
    pub fn render(&self, t: usize, size: usize) -> Vec<u8> {
        let tf = t as f32;
        let d = self.behaviour.drift;
        let shift = (0.012 * (tf * 0.13 + d.2).sin() * d.0, 0.01 * (tf * 0.1 + d.3).sin() * d.1);
        let frame_seed = self.seed ^ (self.subject << 20) ^ ((self.class as u64) << 40) ^ t as u64;
        self.scene.render(&self.expression(t), size, shift, frame_seed)
    }
}

/// Puts gesture `class` at strength `g` (0–1) on a face; `tilt_side` (±1) is the side a
/// head tilt rolls to. The one description of every gesture's look, for clips and the live actor.
pub fn apply_gesture(e: &mut Expression, class: &str, g: f32, tilt_side: f32) {
    match class {
        "smile" => {
            e.smile = g;
            e.cheek_raise = [0.35 * g, 0.35 * g];
        }
        "frown" => {
            e.smile = -g;
            e.brow_lower = g;
        }
        "raise_eyebrows" => e.brow_raise = g,
        "blink_left" => e.eye_open[0] = 1.0 - g,
        "blink_right" => e.eye_open[1] = 1.0 - g,
        "mouth_open" => e.mouth_open = g,
        "puff_cheeks" => e.puff = g,
        "lip_bite" => e.lip_bite = g,
        "wink" => {
            // A held one-eye closure with the same-side cheek raised (image-left eye; the
            // flip augmentation makes image-right winks).
            e.eye_open[0] = 1.0 - g;
            e.cheek_raise[0] = g;
            e.smile = 0.25 * g;
        }
        "head_tilt" => e.roll += 0.35 * g * tilt_side,
        "eyes_closed" => e.eye_open = [1.0 - g, 1.0 - g],
        _ => {}
    }
}
