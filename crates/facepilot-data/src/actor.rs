//! The live synthetic actor: one subject in front of a camera performing a script of gestures,
//! with neutral behaviour (two-eye blinks, talking, head motion) in between — the real-time
//! counterpart of `facepilot gen`. It knows the ground truth of every frame (which gesture,
//! onset, apex, end, and where the face is) so everything downstream can be scored.

use crate::clip::{FPS, Timing, apply_gesture, hold_frames};
use crate::face::{Expression, Identity};
use crate::render::Scene;
use crate::rng::Rng;
use facepilot_gestures::{CLASSES, CUSTOM_GESTURES, gesture_id, gesture_name};

/// One scripted gesture.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptStep {
    /// When it starts, seconds from the start.
    pub at_s: f32,
    /// The gesture (a DESIGN §2 class name).
    pub gesture: String,
}

/// A script: gestures and their start times.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Script {
    /// In time order.
    pub steps: Vec<ScriptStep>,
}

impl Script {
    /// Parses lines of `<seconds> <gesture>` (`#` starts a comment).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut steps = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut parts = line.split_whitespace();
            let (Some(t), Some(g), None) = (parts.next(), parts.next(), parts.next()) else {
                return Err(format!("line {}: expected `<seconds> <gesture>`, got {raw:?}", i + 1));
            };
            let at_s: f32 = t.parse().map_err(|_| format!("line {}: {t:?} is not a time in seconds", i + 1))?;
            if !at_s.is_finite() || at_s < 0.0 {
                return Err(format!("line {}: time {t} must be ≥ 0", i + 1));
            }
            if gesture_id(g).is_none() || g == "neutral" {
                let known: Vec<&str> = CLASSES[1..].iter().chain(CUSTOM_GESTURES.iter()).copied().collect();
                return Err(format!("line {}: unknown gesture {g:?} (one of {})", i + 1, known.join(", ")));
            }
            steps.push(ScriptStep { at_s, gesture: g.to_string() });
        }
        steps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        for w in steps.windows(2) {
            if w[1].at_s - w[0].at_s < 0.9 {
                return Err(format!(
                    "gestures at {:.2} s and {:.2} s are closer than 0.9 s: a gesture needs time to end",
                    w[0].at_s, w[1].at_s
                ));
            }
        }
        Ok(Self { steps })
    }

    /// A random script: a gesture every 1.6–2.6 s over `seconds`, starting after a second.
    pub fn random(seconds: f32, seed: u64) -> Self {
        let mut r = Rng::new(seed ^ 0x5c1217);
        let mut t = 1.0;
        let mut steps = Vec::new();
        while t < seconds - 1.5 {
            let g = CLASSES[1 + r.below(CLASSES.len() - 1)];
            steps.push(ScriptStep { at_s: t, gesture: g.to_string() });
            t += r.range(1.6, 2.6);
        }
        Self { steps }
    }

    /// The same script `seconds` later (a neutral face until then).
    pub fn delayed(mut self, seconds: f32) -> Self {
        for step in &mut self.steps {
            step.at_s += seconds;
        }
        self
    }

    /// Seconds until the last gesture is over.
    pub fn duration_s(&self) -> f32 {
        self.steps.last().map(|s| s.at_s + 1.5).unwrap_or(0.0)
    }
}

/// A performed gesture, in frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Performance {
    /// Gesture id ([`gesture_name`]: a class id, or a custom gesture's after them).
    pub class: usize,
    /// Its timing (frames from the start of the session).
    pub timing: Timing,
}

impl Performance {
    /// Last frame with any of the gesture.
    pub fn end(&self) -> f32 {
        self.timing.onset + self.timing.rise + self.timing.hold + self.timing.fall
    }
}

/// What is true about one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The face's canonical crop (the framing training frames have): centre x, y and side, pixels.
    pub face: (f32, f32, f32),
    /// The gesture under way (index into the actor's performances), if any.
    pub performing: Option<usize>,
}

/// A subject in front of the camera.
#[derive(Debug, Clone)]
pub struct Actor {
    scene: Scene,
    subject: u64,
    seed: u64,
    /// The scripted gestures as performed.
    pub performances: Vec<Performance>,
    blinks: Vec<f32>,
    talk: Vec<(f32, f32, f32)>,
    /// Spans (first frame, frames) where the actor looks around when asked to.
    looks: Vec<(f32, f32)>,
    drift: [f32; 6],
    rng: Rng,
}

/// A gesture's timing as this actor performs it, starting at frame `onset`.
fn perform_timing(class: usize, onset: f32, r: &mut Rng) -> Timing {
    let speed = r.range(0.8, 1.25);
    let rise = (r.range(2.0, 4.0) / speed).max(1.0);
    let fall = (r.range(2.0, 5.0) / speed).max(1.0);
    let hold = (hold_frames(gesture_name(class).unwrap_or("neutral"), r) / speed).max(1.0);
    Timing { onset, rise, hold, fall, intensity: r.range(0.8, 1.0) }
}

impl Actor {
    /// `subject` performing `script`; lighting, background and the in-between behaviour are
    /// drawn from `seed`.
    pub fn new(subject: u64, seed: u64, script: &Script) -> Self {
        Self::staged(subject, seed, seed, script)
    }

    /// As [`Actor::new`], but the room — light, background, camera noise — drawn from
    /// `stage_seed`, the behaviour from `seed`: the same person in the same room on another day,
    /// or in another room doing the same. `stage_seed == seed` is [`Actor::new`].
    pub fn staged(subject: u64, seed: u64, stage_seed: u64, script: &Script) -> Self {
        let mut r = Rng::derive(seed, subject, 0xac70);
        // The behaviour's stream passes the scene's draws either way, so it is the same for any stage.
        let own = Scene::new(Identity::new(subject), &mut r);
        let mut scene = if stage_seed == seed {
            own
        } else {
            Scene::new(Identity::new(subject), &mut Rng::derive(stage_seed, subject, 0xac70))
        };
        // A camera view: the face smaller than in a crop, so it can move and be found. At a
        // quarter of the side, a 160² camera's face crop is 80 px: the model's input at the
        // pixel scale training frames were rendered at.
        scene.scale = 0.25;
        scene.center = (0.5, 0.5);
        let performances: Vec<Performance> = script
            .steps
            .iter()
            .map(|s| {
                let class = gesture_id(&s.gesture).unwrap_or(0);
                Performance { class, timing: perform_timing(class, s.at_s * FPS, &mut r) }
            })
            .collect();
        // Neutral behaviour (kept away from gestures when drawn, see `expression`): a two-eye
        // blink every 2–5 s, talking now and then, over a long horizon.
        let horizon = script.duration_s().max(600.0) * FPS;
        let mut blinks = Vec::new();
        let mut f = r.range(10.0, 60.0);
        while f < horizon {
            blinks.push(f);
            f += r.range(60.0, 150.0);
        }
        let mut talk = Vec::new();
        let mut f = r.range(30.0, 120.0);
        while f < horizon {
            let len = r.range(15.0, 45.0);
            talk.push((f, len, r.range(0.1, 0.28)));
            f += len + r.range(90.0, 240.0);
        }
        let tau = std::f32::consts::TAU;
        let drift = [
            r.range(-1.0, 1.0),
            r.range(-1.0, 1.0),
            r.range(0.0, tau),
            r.range(0.0, tau),
            r.range(0.5, 1.0),
            r.range(0.5, 1.0),
        ];
        Self { scene, subject, seed, performances, blinks, talk, looks: Vec::new(), drift, rng: r }
    }

    /// Moves the camera: the face `scale` times as large, its centre at `centre` (fractions of
    /// the side; 1 and (0.5, 0.5) leave it where it was).
    pub fn move_camera(&mut self, scale: f32, centre: (f32, f32)) {
        self.scene.scale *= scale;
        self.scene.center = centre;
    }

    /// Performs `class` starting at frame `onset` (a live decision, e.g. the demo's pilot);
    /// returns the performance's index.
    pub fn perform(&mut self, class: usize, onset: f32) -> usize {
        let timing = perform_timing(class, onset, &mut self.rng);
        self.performances.push(Performance { class, timing });
        self.performances.len() - 1
    }

    /// Talks for `frames` frames from frame `start` when asked to (an enrollment's prompt): the
    /// mouth moves as in the actor's own talking, however busy it otherwise is.
    pub fn talk_now(&mut self, start: f32, frames: f32) {
        let amp = self.rng.range(0.15, 0.28);
        self.talk.push((start, frames, amp));
    }

    /// Looks around for `frames` frames from frame `start`: the head turns and nods further
    /// than its usual drift.
    pub fn look_around(&mut self, start: f32, frames: f32) {
        self.looks.push((start, frames));
    }

    /// A person's delay between a prompt and the gesture, frames (0.3–0.8 s, from its own seed).
    pub fn reaction_frames(&mut self) -> f32 {
        self.rng.range(0.3, 0.8) * FPS
    }

    /// Whether any gesture overlaps frames `a..b`.
    fn busy(&self, a: f32, b: f32) -> bool {
        self.performances.iter().any(|p| p.timing.onset < b && p.end() > a)
    }

    fn tilt_side(&self) -> f32 {
        if self.subject.is_multiple_of(2) { 1.0 } else { -1.0 }
    }

    /// The expression at frame `t`.
    pub fn expression(&self, t: u64) -> (Expression, Option<usize>) {
        let tf = t as f32;
        let d = &self.drift;
        let mut e = Expression::neutral();
        e.yaw = 0.25 * d[0] * (tf * 0.05 + d[2]).sin();
        e.pitch = 0.2 * d[1] * (tf * 0.04 + d[3]).sin();
        e.roll = 0.04 * (tf * 0.03 + d[2]).sin() * d[1];
        for &b in &self.blinks {
            let closed = (1.0 - (tf - b - 1.0).abs() / 1.5).max(0.0);
            if closed > 0.0 && !self.busy(b - 6.0, b + 8.0) {
                e.eye_open = [1.0 - closed, 1.0 - closed];
            }
        }
        for &(start, len, amp) in &self.talk {
            if tf >= start && tf < start + len && !self.busy(start - 6.0, start + len + 6.0) {
                e.mouth_open = amp * (0.5 + 0.5 * (tf * 1.3).sin()).powi(2);
            }
        }
        for &(start, len) in &self.looks {
            if tf >= start && tf < start + len {
                // Ease in and out over a third of a second, so the head does not jump.
                let k = ((tf - start).min(start + len - tf) / 10.0).min(1.0);
                let u = (tf - start) / len * std::f32::consts::TAU;
                e.yaw += k * 0.45 * u.sin();
                e.pitch += k * 0.2 * (2.0 * u).sin();
            }
        }
        let mut performing = None;
        for (i, p) in self.performances.iter().enumerate() {
            let g = p.timing.envelope(tf);
            if g > 0.0 {
                apply_gesture(&mut e, gesture_name(p.class).unwrap_or("neutral"), g, self.tilt_side());
                performing = Some(i);
            }
        }
        (e, performing)
    }

    /// The face centre at frame `t` (fraction of the side): a slow wander around the middle.
    fn centre(&self, t: u64) -> (f32, f32) {
        let tf = t as f32;
        let d = &self.drift;
        (0.5 + 0.08 * d[4] * (tf * 0.021 + d[2]).sin(), 0.5 + 0.06 * d[5] * (tf * 0.017 + d[3]).cos())
    }

    /// Renders frame `t` (`size × size` RGB) and its truth.
    pub fn frame(&self, t: u64, size: usize) -> (Vec<u8>, Truth) {
        let (e, performing) = self.expression(t);
        let (cx, cy) = self.centre(t);
        let (cx, cy) = (cx - 0.5 + self.scene.center.0, cy - 0.5 + self.scene.center.1);
        let shift = (cx - self.scene.center.0, cy - self.scene.center.1);
        let rgb = self.scene.render(&e, size, shift, self.seed ^ (self.subject << 20) ^ t);
        let n = size as f32;
        // Training frames span ±1 face unit (half height) around the face centre.
        let face = (cx * n, cy * n, 2.0 * self.scene.scale * n);
        (rgb, Truth { face, performing })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_parse_and_bad_lines_are_named() {
        let s = Script::parse("# warm up\n1.0 mouth_open\n3 smile  # go\n").unwrap();
        assert_eq!(s.steps.len(), 2);
        assert_eq!(s.steps[1], ScriptStep { at_s: 3.0, gesture: "smile".into() });
        assert!(Script::parse("1.0 dance").unwrap_err().contains("unknown gesture \"dance\""));
        assert!(Script::parse("x smile").unwrap_err().contains("line 1"));
        assert!(Script::parse("1 smile\n1.2 frown").unwrap_err().contains("closer"));
        assert!(Script::parse("1 neutral").is_err());
    }

    #[test]
    fn the_actor_performs_the_script_and_knows_it() {
        let script = Script::parse("1.0 smile\n3.0 blink_left").unwrap();
        let a = Actor::new(3, 7, &script);
        assert_eq!(a.performances.len(), 2);
        let apex = a.performances[0].timing.apex() as u64;
        let (e, p) = a.expression(apex);
        assert_eq!(p, Some(0));
        assert!(e.smile > 0.7);
        assert_eq!(a.expression(5).1, None);
        let (rgb, truth) = a.frame(apex, 96);
        assert_eq!(rgb.len(), 96 * 96 * 3);
        assert!((truth.face.2 - 48.0).abs() < 0.01);
        // Deterministic.
        assert_eq!(Actor::new(3, 7, &script).frame(40, 64).0, a.frame(40, 64).0);
    }
}
