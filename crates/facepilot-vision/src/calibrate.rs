//! Per-user calibration: a few seconds of the user's resting face, before any command, raise the
//! threshold of each gesture that face already scores at rest, so that this user's neutral look
//! does not fire it. A few faces score a gesture at rest for most of their frames (a full beard
//! in a light close to its colour reads as puffed cheeks); no threshold fixed for everyone
//! separates their rest from their gesture, but their own rest shows where it lies.

use serde::Serialize;

/// Added to the highest score seen at rest: the calibration saw seconds, the session is longer.
pub const MARGIN: f32 = 0.05;
/// A threshold above this could hardly be reached by the gesture itself: the gesture is
/// switched off for the session instead (and the user told).
pub const CAP: f32 = 0.98;

/// Seconds from the first frame until a calibration of `seconds` is over: it watches windows,
/// so it starts once the first is full (`window_span` frames at the synthetic actor's 30 FPS).
/// What the actor keeps a neutral face for, before its script.
pub fn lead_s(seconds: f64, window_span: usize) -> f64 {
    if seconds > 0.0 { seconds + window_span as f64 / f64::from(facepilot_data::clip::FPS) } else { 0.0 }
}

/// What calibration changed for one gesture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Adjustment {
    /// The gesture.
    pub gesture: String,
    /// The highest probability it had on the resting face.
    pub rest_peak: f32,
    /// Its threshold before.
    pub before: f32,
    /// Its threshold now; `None`: switched off for the session.
    pub after: Option<f32>,
}

impl std::fmt::Display for Adjustment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.after {
            Some(t) => {
                write!(f, "{} threshold {:.2} → {t:.2} (rest reached {:.2})", self.gesture, self.before, self.rest_peak)
            }
            None => write!(
                f,
                "{} off: your resting face already scores it {:.2}, too near 1 for a threshold above it",
                self.gesture, self.rest_peak
            ),
        }
    }
}

/// What a calibration changed, on one line.
pub fn calibration_text(changes: &[Adjustment]) -> String {
    if changes.is_empty() {
        return "no threshold changed (the resting face scores no gesture near its threshold)".into();
    }
    changes.iter().map(|c| c.to_string()).collect::<Vec<_>>().join("; ")
}

/// Gathers the resting face's scores for `seconds` of capture time.
#[derive(Debug, Clone)]
pub struct Calibration {
    seconds: f64,
    started_us: Option<u64>,
    peaks: Vec<f32>,
    frames: usize,
}

impl Calibration {
    /// A calibration over `seconds` of frames, for `classes` probabilities per frame.
    pub fn new(seconds: f64, classes: usize) -> Self {
        Self { seconds, started_us: None, peaks: vec![0.0; classes], frames: 0 }
    }

    /// Frames observed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Takes one frame's probabilities; true once `seconds` have passed since the first.
    pub fn observe(&mut self, probs: &[f32], captured_at_us: u64) -> bool {
        let start = *self.started_us.get_or_insert(captured_at_us);
        for (peak, &p) in self.peaks.iter_mut().zip(probs) {
            *peak = peak.max(p);
        }
        self.frames += 1;
        captured_at_us.saturating_sub(start) as f64 >= self.seconds * 1e6
    }

    /// The thresholds for this user (`f32::INFINITY`: off) and what changed, from the profile's
    /// `thresholds` (logit order). `neutral` is never a command and is left alone.
    pub fn adjust(
        &self,
        classes: &[String],
        thresholds: &[f32],
        neutral: Option<usize>,
    ) -> (Vec<f32>, Vec<Adjustment>) {
        let mut out = thresholds.to_vec();
        let mut changes = Vec::new();
        for (g, (t, &peak)) in out.iter_mut().zip(&self.peaks).enumerate() {
            let need = peak + MARGIN;
            if Some(g) == neutral || need <= *t {
                continue;
            }
            let after = (need <= CAP).then_some(need);
            changes.push(Adjustment { gesture: classes[g].clone(), rest_peak: peak, before: *t, after });
            *t = after.unwrap_or(f32::INFINITY);
        }
        (out, changes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["neutral", "smile", "puff_cheeks", "wink"].iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn it_ends_after_its_time_and_keeps_each_class_peak() {
        let mut c = Calibration::new(1.0, 4);
        assert!(!c.observe(&[0.9, 0.05, 0.05, 0.0], 5_000_000));
        assert!(!c.observe(&[0.2, 0.0, 0.8, 0.0], 5_500_000));
        assert!(c.observe(&[0.9, 0.1, 0.0, 0.0], 6_000_000));
        assert_eq!(c.frames(), 3);
        assert_eq!(c.peaks, vec![0.9, 0.1, 0.8, 0.0]);
    }

    #[test]
    fn only_gestures_the_rest_reaches_are_raised_and_past_the_cap_they_are_off() {
        let mut c = Calibration::new(0.0, 4);
        c.observe(&[0.99, 0.3, 0.0, 0.0], 0);
        c.observe(&[0.1, 0.0, 0.0, 0.7], 33_000);
        let (t, changes) = c.adjust(&names(), &[0.7, 0.7, 0.7, 0.7], Some(0));
        assert_eq!(t[..3], [0.7, 0.7, 0.7], "neutral and gestures below the threshold at rest stay");
        assert!((t[3] - 0.75).abs() < 1e-6);
        assert_eq!(changes.len(), 1);
        assert_eq!(changes[0].gesture, "wink");
        c.observe(&[0.0, 0.0, 0.97, 0.0], 66_000);
        let (t, changes) = c.adjust(&names(), &[0.7, 0.7, 0.7, 0.7], Some(0));
        assert_eq!(t[2], f32::INFINITY);
        assert_eq!(changes[0].after, None);
        assert!(changes[0].to_string().contains("puff_cheeks off"), "{}", changes[0]);
    }
}
