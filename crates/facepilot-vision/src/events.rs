//! From per-frame class probabilities to gesture events: a per-gesture probability threshold,
//! N-of-M frame voting, tap (once per gesture, which goes on while it stays the top class at
//! 90 % of its threshold, `release`) or hold (repeat while held) triggers, a
//! cool-down, a confirmation wait for gestures whose start looks like another's (`[supersede]`),
//! and the face-lost rule (no face for `face_lost_ms` → `STOP`). Every event
//! carries its frame's capture time, so latency can be measured end to end.

use std::collections::{BTreeMap, VecDeque};

use facepilot_model::infer::argmax;
use facepilot_protocol::bindings::{Profile, Trigger};
use facepilot_protocol::command::Command;

/// Frame clocks in whole microseconds put 30 FPS frames 33,333 µs apart, so nine frame periods
/// come to 299,997 µs: the face-lost rule takes a face unseen for within this of `face_lost_ms`
/// as unseen for `face_lost_ms`.
const CLOCK_SLACK_US: u64 = 1_000;

/// What the event stage decided.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A gesture fired.
    Gesture {
        /// Class name.
        gesture: String,
        /// Its command, if the profile binds one.
        command: Option<Command>,
        /// Its probability on the firing frame.
        probability: f32,
        /// Capture time of the firing frame, µs.
        captured_at_us: u64,
        /// The firing frame's number.
        frame: u64,
        /// The frame whose votes decided it: the firing frame, or, for a gesture that waited
        /// for its confirmation (`[supersede]`), the frame it began to wait on.
        voted_frame: u64,
    },
    /// No face for the profile's `face_lost_ms`: the robot must stop.
    FaceLost {
        /// Capture time of the frame that decided it, µs.
        captured_at_us: u64,
    },
    /// The face is back after a [`Event::FaceLost`].
    FaceBack {
        /// Capture time, µs.
        captured_at_us: u64,
    },
    /// The user pressed the emergency stop (space bar, STOP button, Ctrl-C): `STOP`, whatever
    /// the face does. The real-time loop adds it; the engine never does.
    EmergencyStop {
        /// Capture time of the frame it was noticed on, µs.
        captured_at_us: u64,
    },
}

/// One frame of the voting window: its top class where it is under way (at `release` of its
/// threshold; `None` for neutral or under that), and whether it votes for it (at its threshold).
#[derive(Debug, Clone, Copy)]
struct Reading {
    going_on: Option<usize>,
    vote: bool,
}

/// The event stage for one profile.
#[derive(Debug, Clone)]
pub struct EventEngine {
    classes: Vec<String>,
    neutral: Option<usize>,
    thresholds: Vec<f32>,
    triggers: Vec<Trigger>,
    commands: Vec<Option<Command>>,
    votes: usize,
    window: usize,
    cooldown_us: u64,
    face_lost_us: u64,
    /// The window's frames, oldest first.
    history: VecDeque<Reading>,
    release: f32,
    active: Option<usize>,
    last_fired: BTreeMap<usize, u64>,
    /// Per class, the last frame time it had a vote (to know a superseder is still under way).
    last_voted: Vec<Option<u64>>,
    face_lost: bool,
    /// Per class, the class whose start looks like it (profile `[supersede]`).
    superseded_by: Vec<Option<usize>>,
    confirm_us: u64,
    /// A gesture waiting for its confirmation: class, probability, when it is due, the frame
    /// its votes decided it on.
    pending: Option<(usize, f32, u64, u64)>,
}

impl EventEngine {
    /// The stage for `profile` over the recognizer's `classes` (logit order).
    pub fn new(profile: &Profile, classes: &[String]) -> Self {
        let e = &profile.events;
        Self {
            classes: classes.to_vec(),
            neutral: classes.iter().position(|c| c == "neutral"),
            thresholds: classes.iter().map(|c| profile.thresholds.get(c).copied().unwrap_or(e.threshold)).collect(),
            triggers: classes.iter().map(|c| profile.triggers.get(c).copied().unwrap_or_default()).collect(),
            commands: classes.iter().map(|c| profile.bindings.get(c).copied()).collect(),
            votes: e.votes.max(1),
            window: e.window.max(e.votes).max(1),
            cooldown_us: e.cooldown_ms * 1000,
            face_lost_us: e.face_lost_ms * 1000,
            history: VecDeque::new(),
            release: e.release,
            active: None,
            last_fired: BTreeMap::new(),
            last_voted: vec![None; classes.len()],
            face_lost: false,
            superseded_by: classes
                .iter()
                .map(|c| profile.supersede.get(c).and_then(|s| classes.iter().position(|k| k == s)))
                .collect(),
            confirm_us: e.confirm_ms * 1000,
            pending: None,
        }
    }

    /// The threshold of each class, in logit order.
    pub fn thresholds(&self) -> &[f32] {
        &self.thresholds
    }

    /// Replaces the thresholds (logit order; `f32::INFINITY` switches a gesture off), as a
    /// user's calibration does.
    pub fn set_thresholds(&mut self, thresholds: Vec<f32>) {
        if thresholds.len() == self.thresholds.len() {
            self.thresholds = thresholds;
        }
    }

    /// The `neutral` class, if the recognizer has one.
    pub fn neutral(&self) -> Option<usize> {
        self.neutral
    }

    /// Takes one frame's probabilities.
    pub fn on_probabilities(&mut self, probs: &[f32], captured_at_us: u64, frame: u64) -> Vec<Event> {
        let mut out = Vec::new();
        // A gesture that waited long enough for the one that supersedes it: decided now, on
        // this frame (so its latency counts the wait).
        if let Some((g, probability, due, voted_frame)) = self.pending
            && captured_at_us >= due
        {
            out.push(self.gesture(g, probability, captured_at_us, frame, voted_frame));
            self.pending = None;
        }
        let top = argmax(probs);
        let gesture = Some(top) != self.neutral && top < self.thresholds.len();
        let reading = Reading {
            going_on: (gesture && probs[top] >= self.release * self.thresholds[top]).then_some(top),
            vote: gesture && probs[top] >= self.thresholds[top],
        };
        self.history.push_back(reading);
        while self.history.len() > self.window {
            self.history.pop_front();
        }
        // A gesture has ended once no frame of the window shows it going on (top, at `release`
        // of its threshold): one that wavers under its threshold mid-way does not start again.
        if let Some(a) = self.active
            && !self.history.iter().any(|r| r.going_on == Some(a))
        {
            self.active = None;
        }
        let Some(g) = reading.going_on.filter(|_| reading.vote) else { return out };
        self.last_voted[g] = Some(captured_at_us);
        let count = self.history.iter().filter(|r| r.vote && r.going_on == Some(g)).count();
        if count < self.votes {
            return out;
        }
        let cooled = self.last_fired.get(&g).is_none_or(|&t| captured_at_us.saturating_sub(t) >= self.cooldown_us);
        let fire = match self.triggers[g] {
            Trigger::Tap => self.active != Some(g) && cooled,
            Trigger::Hold => cooled,
        };
        self.active = Some(g);
        if fire {
            self.last_fired.insert(g, captured_at_us);
            if let Some((p, _, _, _)) = self.pending
                && self.superseded_by[p] == Some(g)
            {
                self.pending = None; // it was the start of this one
            }
            match self.superseded_by[g] {
                Some(s) => {
                    // The superseder was under way (it votes on every frame it fires, too) within
                    // the confirmation time: this is its tail (a wink's eye reopening looks like
                    // a left blink).
                    let recent = self.last_voted[s].is_some_and(|t| captured_at_us.saturating_sub(t) < self.confirm_us);
                    if !recent {
                        self.pending = Some((g, probs[g], captured_at_us + self.confirm_us, frame));
                    }
                }
                None => out.push(self.gesture(g, probs[g], captured_at_us, frame, frame)),
            }
        }
        out
    }

    fn gesture(&self, g: usize, probability: f32, captured_at_us: u64, frame: u64, voted_frame: u64) -> Event {
        Event::Gesture {
            gesture: self.classes[g].clone(),
            command: self.commands[g],
            probability,
            captured_at_us,
            frame,
            voted_frame,
        }
    }

    /// Takes the face tracker's news for a frame: when the face was last seen. The face is lost
    /// on the frame where it has gone unseen for `face_lost_ms` since its last sighting: at 30 FPS
    /// the ninth faceless frame, 267 ms after the first, so that the `STOP` reaches the robot
    /// within `face_lost_ms` of the face's going, the link's time included.
    pub fn on_face(&mut self, last_seen_us: Option<u64>, captured_at_us: u64) -> Option<Event> {
        let lost = last_seen_us.is_none_or(|t| {
            // Seen on this very frame is never lost, however short `face_lost_ms`.
            let unseen = captured_at_us.saturating_sub(t);
            unseen > 0 && unseen + CLOCK_SLACK_US >= self.face_lost_us
        });
        match (lost, self.face_lost) {
            (true, false) => {
                self.face_lost = true;
                self.history.clear();
                self.active = None;
                self.pending = None;
                Some(Event::FaceLost { captured_at_us })
            }
            (false, true) => {
                self.face_lost = false;
                Some(Event::FaceBack { captured_at_us })
            }
            _ => None,
        }
    }

    /// Whether the face counts as lost.
    pub fn face_is_lost(&self) -> bool {
        self.face_lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> Vec<String> {
        facepilot_gestures::CLASSES.iter().map(|s| s.to_string()).collect()
    }

    fn probs(class: usize, p: f32) -> Vec<f32> {
        let mut v = vec![(1.0 - p) / 10.0; 11];
        v[class] = p;
        v
    }

    /// Feeds `stream` (class, probability) at 30 FPS; returns (frame, gesture) of each event.
    fn run(engine: &mut EventEngine, stream: &[(usize, f32)]) -> Vec<(u64, String)> {
        let mut out = Vec::new();
        for (i, &(c, p)) in stream.iter().enumerate() {
            let t = i as u64 * 33_333;
            for e in engine.on_probabilities(&probs(c, p), t, i as u64) {
                if let Event::Gesture { gesture, frame, captured_at_us, voted_frame, .. } = e {
                    assert_eq!(captured_at_us, t);
                    // Only a gesture that waits for its confirmation was decided earlier.
                    if gesture != "blink_left" {
                        assert_eq!(voted_frame, frame, "{gesture}");
                    }
                    out.push((frame, gesture));
                }
            }
        }
        out
    }

    #[test]
    fn a_tap_fires_once_after_enough_votes_and_neutral_never_fires() {
        let mut e = EventEngine::new(&Profile::default(), &classes());
        // Neutral for a while, even with high confidence: nothing.
        let mut s = vec![(0, 0.99); 20];
        // Smile held for 12 frames: one event, on its third frame (3 of 5 votes).
        s.extend(vec![(1, 0.9); 12]);
        s.extend(vec![(0, 0.9); 10]);
        let ev = run(&mut e, &s);
        assert_eq!(ev, vec![(22, "smile".to_string())]);
    }

    #[test]
    fn low_probability_and_flicker_do_not_fire() {
        let mut e = EventEngine::new(&Profile::default(), &classes());
        // Below the 0.7 threshold.
        assert!(run(&mut e, &[(2, 0.6); 10]).is_empty());
        // Two-frame blips, never 3 votes of 5.
        let blips: Vec<(usize, f32)> = (0..30).map(|i| if i % 4 < 1 { (3, 0.95) } else { (0, 0.9) }).collect();
        assert!(run(&mut e, &blips).is_empty());
    }

    #[test]
    fn hold_repeats_every_cooldown_and_tap_needs_the_gesture_to_end() {
        let mut p = Profile::default();
        p.triggers.insert("raise_eyebrows".into(), Trigger::Hold);
        let mut e = EventEngine::new(&p, &classes());
        // 40 frames ≈ 1.33 s of raised eyebrows with a 400 ms cool-down: fires at frame 2, then
        // on the first frame at least 400 ms later, every 13 frames.
        let ev = run(&mut e, &[(3, 0.9); 40]);
        let frames: Vec<u64> = ev.iter().map(|(f, _)| *f).collect();
        assert_eq!(frames, vec![2, 15, 28]);
        // Tap: two smiles with a short neutral gap inside the voting window count as one.
        let mut e = EventEngine::new(&Profile::default(), &classes());
        let mut s = vec![(1, 0.9); 8];
        s.extend(vec![(0, 0.9); 2]);
        s.extend(vec![(1, 0.9); 8]);
        assert_eq!(run(&mut e, &s).len(), 1);
        // … but after the gesture ended (a full window without it) and the cool-down, again.
        s.extend(vec![(0, 0.9); 12]);
        s.extend(vec![(1, 0.9); 8]);
        assert_eq!(run(&mut EventEngine::new(&Profile::default(), &classes()), &s).len(), 2);
    }

    #[test]
    fn a_tap_that_wavers_under_its_threshold_mid_way_fires_once() {
        // A puff at 0.8, then 0.65 for 15 frames (under the 0.7 threshold by less than a tenth,
        // still the top class, longer than the window and the cool-down), then 0.8 again: one
        // gesture (82011's enrolled puff did this and fired twice).
        let wavering = |low: f32| {
            let mut s = vec![(0, 0.9); 5];
            s.extend(vec![(7, 0.8); 8]);
            s.extend(vec![(7, low); 15]);
            s.extend(vec![(7, 0.8); 8]);
            s.extend(vec![(0, 0.9); 10]);
            s
        };
        assert_eq!(run(&mut EventEngine::new(&Profile::default(), &classes()), &wavering(0.65)).len(), 1);
        // Further under it, the puff has ended and the next rise is a new one; with `release`
        // 1 (the threshold itself) the small waver ended it too.
        assert_eq!(run(&mut EventEngine::new(&Profile::default(), &classes()), &wavering(0.6)).len(), 2);
        let mut strict = Profile::default();
        strict.events.release = 1.0;
        assert_eq!(run(&mut EventEngine::new(&strict, &classes()), &wavering(0.65)).len(), 2);
    }

    #[test]
    fn per_gesture_thresholds_apply() {
        let mut p = Profile::default();
        p.thresholds.insert("wink".into(), 0.95);
        let mut e = EventEngine::new(&p, &classes());
        assert!(run(&mut e, &[(9, 0.9); 10]).is_empty());
        assert_eq!(run(&mut e, &[(9, 0.97); 10]).len(), 1);
    }

    #[test]
    fn losing_the_face_for_300_ms_says_stop_once_and_recovers() {
        let mut e = EventEngine::new(&Profile::default(), &classes());
        assert_eq!(e.on_face(Some(0), 100_000), None);
        assert_eq!(e.on_face(Some(0), 298_000), None);
        // Nine 30 FPS frame periods after the last sighting, the clock's rounding aside.
        assert_eq!(e.on_face(Some(0), 299_997), Some(Event::FaceLost { captured_at_us: 299_997 }));
        assert_eq!(e.on_face(Some(0), 400_000), None);
        assert!(e.face_is_lost());
        assert_eq!(e.on_face(Some(450_000), 450_000), Some(Event::FaceBack { captured_at_us: 450_000 }));
        // A face lost at 1 ms: lost on the first frame without it, never on a frame with it.
        let mut p = Profile::default();
        p.events.face_lost_ms = 1;
        let mut e1 = EventEngine::new(&p, &classes());
        assert_eq!(e1.on_face(Some(33_333), 33_333), None);
        assert!(matches!(e1.on_face(Some(33_333), 66_666), Some(Event::FaceLost { .. })));
        // Never seen at all counts as lost.
        let mut e = EventEngine::new(&Profile::default(), &classes());
        assert!(matches!(e.on_face(None, 1), Some(Event::FaceLost { .. })));
    }

    #[test]
    fn after_the_face_is_lost_the_window_is_as_long_as_before() {
        // No cool-down: a smile, 6 frames of rest (more than the 5-frame window), a smile again
        // are two taps, before a face-lost and after it.
        let mut p = Profile::default();
        p.events.cooldown_ms = 0;
        let two = runs(&[(1, 0.9, 8), (0, 0.9, 6), (1, 0.9, 8)]);
        let mut e = EventEngine::new(&p, &classes());
        assert_eq!(run(&mut e, &two).len(), 2);
        assert!(matches!(e.on_face(None, 1), Some(Event::FaceLost { .. })));
        assert!(matches!(e.on_face(Some(2), 2), Some(Event::FaceBack { .. })));
        assert_eq!(run(&mut e, &two).len(), 2);
    }

    /// Runs of `(class, probability, frames)`, one after the other.
    fn runs(parts: &[(usize, f32, usize)]) -> Vec<(usize, f32)> {
        parts.iter().flat_map(|&(c, p, n)| std::iter::repeat_n((c, p), n)).collect()
    }

    /// The gestures `stream` fires under the default profile.
    fn fired(stream: &[(usize, f32)]) -> Vec<(u64, String)> {
        run(&mut EventEngine::new(&Profile::default(), &classes()), stream)
    }

    #[test]
    fn a_blink_that_turns_into_a_wink_gives_the_wink_alone() {
        let (blink, wink) = (4, 9); // blink_left, wink (DESIGN §2 order)
        let names = |f: &[(u64, String)]| f.iter().map(|f| f.1.clone()).collect::<Vec<_>>();
        // A wink: its first frames look like a left blink, then the wink, then the blink again
        // as the eye opens.
        let f = fired(&runs(&[(0, 0.9, 5), (blink, 0.95, 4), (wink, 0.9, 6), (blink, 0.9, 4), (0, 0.9, 20)]));
        assert_eq!(names(&f), ["wink"], "{f:?}");
        // A wink held for a second: its reopening comes long after the wink fired, but right
        // after the wink was last seen, so it is still the wink's tail.
        let f = fired(&runs(&[(0, 0.9, 5), (wink, 0.95, 30), (blink, 0.95, 6), (0, 0.9, 20)]));
        assert_eq!(names(&f), ["wink"], "{f:?}");
        // A real left blink still fires, once its confirmation time (400 ms) has passed, on the
        // frame that decided it.
        let f = fired(&runs(&[(0, 0.9, 5), (blink, 0.95, 4), (0, 0.9, 20)]));
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(f[0].1, "blink_left");
        // Voted at frame 7 (3 of 5, at 233 ms), due 400 ms later: the first frame at or after
        // 633 ms is frame 20 at 30 FPS.
        assert_eq!(f[0].0, 20);
        // It names the frame whose votes decided it, where the wait began: a scorer matches
        // it to the blink by that frame.
        let mut e = EventEngine::new(&Profile::default(), &classes());
        let stream = runs(&[(0, 0.9, 5), (blink, 0.95, 4), (0, 0.9, 20)]);
        let voted: Vec<u64> = (0..stream.len() as u64)
            .flat_map(|i| {
                let (c, p) = stream[i as usize];
                e.on_probabilities(&probs(c, p), i * 33_333, i)
            })
            .filter_map(|ev| match ev {
                Event::Gesture { voted_frame, .. } => Some(voted_frame),
                _ => None,
            })
            .collect();
        assert_eq!(voted, [7]);
    }
}
