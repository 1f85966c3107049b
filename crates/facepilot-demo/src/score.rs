//! Scoring a live session against the synthetic actor's ground truth: which performed gesture
//! gave which command, commands nobody asked for, and the latencies (capture → sent, sent →
//! ack, apex → executed: the paper's lap-time measure).

use std::collections::BTreeMap;

use facepilot_data::actor::Performance;
use facepilot_vision::calibrate::{Adjustment, calibration_text};
use facepilot_vision::live::{Sent, SessionLog};
use serde::Serialize;

use crate::stats::{Percentiles, percentiles};

/// The summary `demo` prints and writes as JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Gestures the actor performed.
    pub gestures_performed: usize,
    /// Performed gestures whose command the robot executed, in order (0–1).
    pub executed_ratio: f64,
    /// Commands no gesture asked for (from neutral behaviour, a wrong class, a repeat).
    pub false_commands: usize,
    /// The false commands by the gesture that fired them.
    pub false_by_gesture: BTreeMap<String, usize>,
    /// Performed gestures that gave no command.
    pub missed: usize,
    /// Performed gestures that gave another gesture's command.
    pub wrong: usize,
    /// Performed gestures whose command was sent after their window, having waited for its
    /// confirmation (`[supersede]`: a short left blink), and counted for them by the frame whose
    /// votes decided it; by the sending frame, each would be a miss and a false command.
    pub sent_after_window: usize,
    /// Commands the robot refused by its rules (counted as executed: the robot ran them).
    pub refused: usize,
    /// Face-lost `STOP`s.
    pub face_lost_stops: usize,
    /// Frames per second over the session.
    pub fps: f64,
    /// Frames processed.
    pub frames: usize,
    /// Frame captured → command sent, ms.
    pub detection_delay_ms: Option<Percentiles>,
    /// Command sent → ack, ms.
    pub round_trip_ms: Option<Percentiles>,
    /// Gesture apex → command executed by the robot, ms.
    pub apex_to_executed_ms: Option<Percentiles>,
    /// Recognizer time per frame (face, crop, features, classify, events), ms.
    pub recognizer_ms: Option<Percentiles>,
    /// Share of one core the recognizer used, its worker's time included (of 2 cores: half this).
    pub recognizer_core_share: f64,
    /// The course's time, s (when finished).
    pub course_time_s: Option<f64>,
    /// Gates passed, gates in the course, parcel delivered.
    pub course: Option<(usize, usize, bool)>,
    /// Performed gesture → the gesture whose command it gave (`none` if none): counts.
    pub confusion: BTreeMap<String, BTreeMap<String, usize>>,
    /// Every performed gesture, in order: (gesture, what it gave).
    pub timeline: Vec<(String, String)>,
    /// What the user's calibration changed (absent: no calibration).
    pub calibration: Option<Vec<Adjustment>>,
}

/// Scores `log`; `performances` is the ground truth (synthetic sources), else only the
/// timings are filled in.
pub fn summarise(log: &SessionLog, performances: Option<&[Performance]>) -> Summary {
    let gesture_sent: Vec<&Sent> = log.sent.iter().filter(|s| s.gesture.is_some()).collect();
    let mut used = vec![false; gesture_sent.len()];
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut timeline = Vec::new();
    let (mut executed, mut missed, mut wrong, mut sent_after_window) = (0, 0, 0, 0);
    let mut apex_ms = Vec::new();
    let perf = performances.unwrap_or(&[]);
    for p in perf {
        let name = facepilot_gestures::gesture_name(p.class).unwrap_or("unknown").to_string();
        // The first command decided from the gesture's onset to 400 ms after its end; decided on
        // the frame whose votes fired it, so that one that waited for its confirmation is still
        // the gesture's own.
        let (lo, hi) = (p.timing.onset - 2.0, p.end() + 12.0);
        let hit = gesture_sent
            .iter()
            .enumerate()
            .find(|(i, s)| !used[*i] && (s.voted_frame as f32) >= lo && (s.voted_frame as f32) <= hi);
        let gave = match hit {
            Some((i, s)) => {
                used[i] = true;
                if s.frame as f32 > hi {
                    sent_after_window += 1;
                }
                let g = s.gesture.clone().unwrap_or_default();
                if g == name {
                    if let Some(a) = log.acks.get(&s.seq) {
                        executed += 1;
                        let apex = p.timing.apex().round().max(0.0) as usize;
                        if let Some(&t) = log.frame_times.get(apex) {
                            apex_ms.push((a.executed_at_us as f64 - t as f64) / 1e3);
                        }
                    }
                } else {
                    wrong += 1;
                }
                g
            }
            None => {
                missed += 1;
                "none".to_string()
            }
        };
        *confusion.entry(name.clone()).or_default().entry(gave.clone()).or_default() += 1;
        timeline.push((name, gave));
    }
    let mut false_by_gesture: BTreeMap<String, usize> = BTreeMap::new();
    if performances.is_some() {
        for (s, _) in gesture_sent.iter().zip(&used).filter(|(_, u)| !**u) {
            *false_by_gesture.entry(s.gesture.clone().unwrap_or_default()).or_default() += 1;
        }
    }
    let false_commands = false_by_gesture.values().sum();
    let delays: Vec<f64> =
        log.sent.iter().map(|s| s.sent_at_us.saturating_sub(s.captured_at_us) as f64 / 1e3).collect();
    let rtts: Vec<f64> = log.acks.values().map(|a| a.round_trip_us as f64 / 1e3).collect();
    let proc_ms: Vec<f64> = log.processing_us.iter().map(|&u| u as f64 / 1e3).collect();
    let busy_s = (log.processing_us.iter().sum::<u64>() + log.background_us) as f64 / 1e6;
    Summary {
        gestures_performed: perf.len(),
        executed_ratio: if perf.is_empty() { 0.0 } else { executed as f64 / perf.len() as f64 },
        false_commands,
        false_by_gesture,
        missed,
        wrong,
        sent_after_window,
        refused: log.acks.values().filter(|a| a.refused).count(),
        face_lost_stops: log.face_lost,
        fps: if log.wall_s > 0.0 { log.frame_times.len() as f64 / log.wall_s } else { 0.0 },
        frames: log.frame_times.len(),
        detection_delay_ms: percentiles(delays),
        round_trip_ms: percentiles(rtts),
        apex_to_executed_ms: percentiles(apex_ms),
        recognizer_ms: percentiles(proc_ms),
        recognizer_core_share: if log.wall_s > 0.0 { busy_s / log.wall_s } else { 0.0 },
        course_time_s: log.course_time_s,
        course: log.course,
        confusion,
        timeline,
        calibration: log.calibration.clone(),
    }
}

impl Summary {
    /// A human-readable report.
    pub fn text(&self) -> String {
        let p = |x: &Option<Percentiles>| match x {
            Some(v) => format!("p50 {:.1} ms, p99 {:.1} ms", v.p50, v.p99),
            None => "—".into(),
        };
        let mut s = String::new();
        s.push_str(&format!(
            "gestures performed {}: executed {:.1}% (missed {}, wrong {}), false commands {}, face-lost stops {}\n",
            self.gestures_performed,
            self.executed_ratio * 100.0,
            self.missed,
            self.wrong,
            self.false_commands,
            self.face_lost_stops
        ));
        if self.sent_after_window > 0 {
            s.push_str(&format!(
                "{} of them sent after the gesture's window, having waited for their confirmation\n",
                self.sent_after_window
            ));
        }
        if !self.false_by_gesture.is_empty() {
            let cells: Vec<String> = self.false_by_gesture.iter().map(|(g, n)| format!("{g} ×{n}")).collect();
            s.push_str(&format!("false commands by gesture: {}\n", cells.join(", ")));
        }
        if let Some(c) = &self.calibration {
            s.push_str(&format!("calibration: {}\n", calibration_text(c)));
        }
        s.push_str(&format!(
            "{} frames at {:.1} FPS; recognizer {} per frame, {:.0}% of one core\n",
            self.frames,
            self.fps,
            p(&self.recognizer_ms),
            self.recognizer_core_share * 100.0
        ));
        s.push_str(&format!("detection delay (capture → sent): {}\n", p(&self.detection_delay_ms)));
        s.push_str(&format!("round trip (sent → ack): {}\n", p(&self.round_trip_ms)));
        s.push_str(&format!("apex → executed: {}\n", p(&self.apex_to_executed_ms)));
        match (self.course_time_s, self.course) {
            (Some(t), _) => s.push_str(&format!("course finished in {t:.1} s\n")),
            (None, Some((g, n, d))) => {
                s.push_str(&format!("course not finished: {g}/{n} gates, parcel delivered: {d}\n"))
            }
            _ => {}
        }
        if !self.confusion.is_empty() {
            s.push_str("performed → gave:\n");
            for (g, row) in &self.confusion {
                let cells: Vec<String> = row.iter().map(|(k, n)| format!("{k} ×{n}")).collect();
                s.push_str(&format!("  {g:<15} {}\n", cells.join(", ")));
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use facepilot_data::clip::Timing;
    use facepilot_protocol::command::Command;
    use facepilot_vision::live::Acked;

    #[test]
    fn commands_are_attributed_to_the_gestures_that_caused_them() {
        let t = |onset| Timing { onset, rise: 3.0, hold: 6.0, fall: 3.0, intensity: 1.0 };
        let perf = vec![Performance { class: 1, timing: t(30.0) }, Performance { class: 4, timing: t(90.0) }];
        let sent = |seq, g: &str, frame| Sent {
            seq,
            gesture: Some(g.into()),
            command: Command::Forward,
            frame,
            voted_frame: frame,
            captured_at_us: frame * 33_333,
            sent_at_us: frame * 33_333 + 2_000,
        };
        let mut log = SessionLog {
            sent: vec![sent(1, "smile", 34), sent(2, "frown", 60), sent(3, "blink_right", 95)],
            frame_times: (0..200).map(|i| i * 33_333).collect(),
            wall_s: 200.0 / 30.0,
            ..Default::default()
        };
        log.acks.insert(1, Acked { executed_at_us: 36 * 33_333, round_trip_us: 400, refused: false });
        let s = summarise(&log, Some(&perf));
        assert_eq!(s.gestures_performed, 2);
        assert_eq!((s.executed_ratio, s.missed, s.wrong, s.false_commands), (0.5, 0, 1, 1));
        assert_eq!(s.confusion["blink_left"]["blink_right"], 1);
        assert_eq!(s.false_by_gesture, BTreeMap::from([("frown".to_string(), 1)]));
        // Apex of the smile is frame 36: executed exactly then.
        assert_eq!(s.apex_to_executed_ms.unwrap().p50, 0.0);
        assert_eq!(s.detection_delay_ms.unwrap().p50, 2.0);
        assert!((s.fps - 30.0).abs() < 1e-9);
    }

    #[test]
    fn a_gesture_that_waited_for_its_confirmation_is_matched_by_the_frame_that_decided_it() {
        // A short left blink (frames 30–36): its votes decide it at frame 36, within the window
        // (its end + 12 = 48), but it waits 400 ms for a wink and is sent at frame 49.
        let perf = vec![Performance {
            class: 4,
            timing: Timing { onset: 30.0, rise: 2.0, hold: 2.0, fall: 2.0, intensity: 1.0 },
        }];
        let blink = |frame, voted_frame| Sent {
            seq: 1,
            gesture: Some("blink_left".into()),
            command: Command::TurnLeft,
            frame,
            voted_frame,
            captured_at_us: frame * 33_333,
            sent_at_us: frame * 33_333 + 2_000,
        };
        let mut log = SessionLog {
            sent: vec![blink(49, 36)],
            frame_times: (0..100).map(|i| i * 33_333).collect(),
            wall_s: 100.0 / 30.0,
            ..Default::default()
        };
        log.acks.insert(1, Acked { executed_at_us: 50 * 33_333, round_trip_us: 400, refused: false });
        let s = summarise(&log, Some(&perf));
        assert_eq!((s.executed_ratio, s.missed, s.false_commands, s.sent_after_window), (1.0, 0, 0, 1));
        // Decided after the window too, it is the blink's miss and a false command.
        log.sent = vec![blink(62, 49)];
        let s = summarise(&log, Some(&perf));
        assert_eq!((s.executed_ratio, s.missed, s.false_commands, s.sent_after_window), (0.0, 1, 1, 0));
    }

    #[test]
    fn the_core_share_counts_the_mirror_views_worker_too() {
        // 30 frames in 1 s, 2 ms each on the loop's thread and 1.5 ms each on the worker.
        let log = SessionLog {
            frame_times: (0..30).map(|i| i * 33_333).collect(),
            processing_us: vec![2_000; 30],
            background_us: 30 * 1_500,
            wall_s: 1.0,
            ..Default::default()
        };
        let s = summarise(&log, None);
        assert!((s.recognizer_core_share - 0.105).abs() < 1e-9, "{}", s.recognizer_core_share);
        assert_eq!(s.recognizer_ms.unwrap().p50, 2.0);
    }
}
