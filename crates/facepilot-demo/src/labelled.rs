//! A labelled recording (a real video, say) scored frame by frame and by event: how often the
//! face was found, how often the top class was the label, which commands the person meant and
//! which they did not, how long the face-lost `STOP` took (`facepilot eval-video`).
//!
//! Rules (labels are set by eye, so an event up to [`SLACK_S`] outside a span still counts for it):
//! - a command in a gesture span, for that gesture: **right** (the span's first gives its
//!   latency from the span's onset);
//! - a command in a gesture span, for another gesture: **wrong class**;
//! - a command in a `neutral`, `other` or unlabelled stretch: **unintended** (a false command);
//! - the face-lost `STOP` is not a gesture's command: it is timed against `none` spans;
//! - a command is placed by the frame whose votes decided it, not by when it was sent: a short
//!   `blink_left` waits out its confirmation (`[supersede]`) and may be sent after its span,
//!   but it is that span's command (its latency is still from the onset to the sending).

use facepilot_vision::labels::{Label, Labels, Span};
use serde::Serialize;

/// How far outside a span an event still counts for it, s.
pub const SLACK_S: f64 = 0.2;

/// What the recognizer did on one frame.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// Time from the recording's start, s.
    pub t_s: f64,
    /// Whether a face was found.
    pub face: bool,
    /// The top class, when the recognizer gave probabilities.
    pub top: Option<String>,
}

/// One event of the session.
#[derive(Debug, Clone, PartialEq)]
pub enum EventRecord {
    /// A gesture that sent a command.
    Command {
        /// Time it was sent, s.
        t_s: f64,
        /// Time of the frame whose votes decided it, s (`t_s` unless it waited for a
        /// confirmation).
        voted_s: f64,
        /// The gesture.
        gesture: String,
        /// The command's name.
        command: String,
    },
    /// The face-lost `STOP`.
    FaceLost {
        /// Time, s.
        t_s: f64,
    },
}

/// The verdict on one command.
#[derive(Debug, Clone, Serialize)]
pub struct CommandVerdict {
    /// Time, s.
    pub t_s: f64,
    /// The gesture and its command.
    pub gesture: String,
    /// The command.
    pub command: String,
    /// What the labels say then.
    pub label: String,
    /// `right`, `wrong class` or `unintended`.
    pub verdict: &'static str,
}

/// One labelled span's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SpanScore {
    /// Start and end, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Its label.
    pub label: String,
    /// Frames in it.
    pub frames: usize,
    /// Frames with a face found.
    pub face_found: usize,
    /// Frames whose top class is the label (`neutral` for `other`).
    pub top_right: usize,
    /// Frames with a top class.
    pub with_top: usize,
    /// The most frequent top class and its share of the frames with one.
    pub top_class: Option<(String, f64)>,
    /// For gesture spans: seconds from onset to its first right command (`None`: missed).
    pub latency_s: Option<f64>,
    /// For `none` spans after a face: seconds from the first faceless frame to the `STOP`.
    pub face_lost_s: Option<f64>,
}

/// The whole score.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingScore {
    /// Frames scored (inside labelled spans).
    pub frames: usize,
    /// Frames that show a face / of them with one found.
    pub face_frames: usize,
    /// See [`RecordingScore::face_frames`].
    pub face_found: usize,
    /// Frames without a face / of them with one "found" anyway.
    pub faceless_frames: usize,
    /// See [`RecordingScore::faceless_frames`].
    pub faceless_found: usize,
    /// Gesture spans (not `neutral`) / with their command.
    pub gesture_spans: usize,
    /// See [`RecordingScore::gesture_spans`].
    pub gesture_spans_hit: usize,
    /// Commands: right, wrong class, unintended.
    pub right: usize,
    /// See [`RecordingScore::right`].
    pub wrong_class: usize,
    /// See [`RecordingScore::right`].
    pub unintended: usize,
    /// Face-lost stops in all.
    pub face_lost_stops: usize,
    /// Per span.
    pub spans: Vec<SpanScore>,
    /// Per command.
    pub commands: Vec<CommandVerdict>,
}

fn is_gesture(l: &Label) -> bool {
    matches!(l, Label::Class(c) if c != "neutral")
}

/// The span an event at `t` belongs to, by index: the gesture span it is in, else one within
/// the slack, else whatever span it is in.
fn span_for(labels: &Labels, t: f64) -> Option<usize> {
    let within = |s: &Span, slack: f64| t >= s.start_s - slack && t < s.end_s + slack;
    let spans = &labels.spans;
    spans
        .iter()
        .position(|s| is_gesture(&s.label) && within(s, 0.0))
        .or_else(|| spans.iter().position(|s| is_gesture(&s.label) && within(s, SLACK_S)))
        .or_else(|| spans.iter().position(|s| within(s, 0.0)))
}

/// Scores a session's frames and events against the labels.
pub fn score(labels: &Labels, frames: &[FrameRecord], events: &[EventRecord]) -> RecordingScore {
    let mut commands = Vec::new();
    let mut first_right: Vec<Option<f64>> = vec![None; labels.spans.len()];
    for e in events {
        let EventRecord::Command { t_s, voted_s, gesture, command } = e else { continue };
        let span = span_for(labels, *voted_s);
        let label = span.map_or("unlabelled".to_string(), |i| labels.spans[i].label.to_string());
        let verdict = match span.map(|i| (i, &labels.spans[i])) {
            Some((i, s)) if is_gesture(&s.label) && s.label == Label::Class(gesture.clone()) => {
                first_right[i].get_or_insert(*t_s);
                "right"
            }
            Some((_, s)) if is_gesture(&s.label) => "wrong class",
            _ => "unintended",
        };
        commands.push(CommandVerdict { t_s: *t_s, gesture: gesture.clone(), command: command.clone(), label, verdict });
    }
    let stops: Vec<f64> =
        events.iter().filter_map(|e| if let EventRecord::FaceLost { t_s } = e { Some(*t_s) } else { None }).collect();
    let mut spans = Vec::new();
    for (i, s) in labels.spans.iter().enumerate() {
        let inside: Vec<&FrameRecord> = frames.iter().filter(|f| f.t_s >= s.start_s && f.t_s < s.end_s).collect();
        let want = match &s.label {
            Label::Class(c) => Some(c.as_str()),
            Label::Other => Some("neutral"),
            Label::NoFace => None,
        };
        let tops: Vec<&str> = inside.iter().filter_map(|f| f.top.as_deref()).collect();
        let mut counts: Vec<(String, usize)> = Vec::new();
        for t in &tops {
            match counts.iter_mut().find(|(c, _)| c == t) {
                Some(c) => c.1 += 1,
                None => counts.push((t.to_string(), 1)),
            }
        }
        counts.sort_by_key(|c| std::cmp::Reverse(c.1));
        let prev_has_face = i > 0 && labels.spans[i - 1].label != Label::NoFace;
        let face_lost_s = (s.label == Label::NoFace && prev_has_face).then(|| {
            // The first frame in the span without a face, then the first STOP after it.
            let first = inside.iter().find(|f| !f.face).map_or(s.start_s, |f| f.t_s);
            stops.iter().find(|&&t| t >= first - 1e-6).map(|t| t - first).unwrap_or(f64::INFINITY)
        });
        spans.push(SpanScore {
            start_s: s.start_s,
            end_s: s.end_s,
            label: s.label.to_string(),
            frames: inside.len(),
            face_found: inside.iter().filter(|f| f.face).count(),
            top_right: want.map_or(0, |w| tops.iter().filter(|&&t| t == w).count()),
            with_top: tops.len(),
            top_class: counts.first().map(|(c, n)| (c.clone(), *n as f64 / tops.len().max(1) as f64)),
            latency_s: first_right[i].map(|t| (t - s.start_s).max(0.0)),
            face_lost_s,
        });
    }
    let count = |v: &str| commands.iter().filter(|c| c.verdict == v).count();
    let faced = |face: bool| spans.iter().filter(move |s| (s.label != "none") == face);
    RecordingScore {
        frames: spans.iter().map(|s| s.frames).sum(),
        face_frames: faced(true).map(|s| s.frames).sum(),
        face_found: faced(true).map(|s| s.face_found).sum(),
        faceless_frames: faced(false).map(|s| s.frames).sum(),
        faceless_found: faced(false).map(|s| s.face_found).sum(),
        gesture_spans: labels.spans.iter().filter(|s| is_gesture(&s.label)).count(),
        gesture_spans_hit: spans.iter().filter(|s| s.latency_s.is_some()).count(),
        right: count("right"),
        wrong_class: count("wrong class"),
        unintended: count("unintended"),
        face_lost_stops: stops.len(),
        spans,
        commands,
    }
}

impl RecordingScore {
    /// A few lines for a terminal.
    pub fn text(&self) -> String {
        let pct = |a: usize, b: usize| {
            if b == 0 { "—".to_string() } else { format!("{:.1}%", 100.0 * a as f64 / b as f64) }
        };
        let mut s = format!(
            "face found in {} of the frames that show one ({}/{})",
            pct(self.face_found, self.face_frames),
            self.face_found,
            self.face_frames
        );
        if self.faceless_frames > 0 {
            s.push_str(&format!(", in {} of those that show none", pct(self.faceless_found, self.faceless_frames)));
        }
        s.push_str(&format!(
            "\ngesture spans with their command: {}/{}; commands right {}, wrong class {}, unintended {}; face-lost stops {}\n",
            self.gesture_spans_hit, self.gesture_spans, self.right, self.wrong_class, self.unintended, self.face_lost_stops
        ));
        s.push_str(
            "span            label        frames  face   top = label  most often        first right / face lost\n",
        );
        for sp in &self.spans {
            let top = match &sp.top_class {
                Some((c, f)) if sp.label != "none" => format!("{c} {:.0}%", 100.0 * f),
                _ => "—".to_string(),
            };
            let when = match (sp.latency_s, sp.face_lost_s) {
                (Some(l), _) => format!("after {:.2} s", l),
                (None, Some(f)) if f.is_finite() => format!("STOP after {:.0} ms", f * 1e3),
                (None, Some(_)) => "no STOP".to_string(),
                (None, None) if sp.label != "neutral" && sp.label != "other" && sp.label != "none" => {
                    "missed".to_string()
                }
                _ => String::new(),
            };
            s.push_str(&format!(
                "{:>5.1}–{:<5.1} s  {:<12} {:>6}  {:>5}  {:>11}  {:<16}  {when}\n",
                sp.start_s,
                sp.end_s,
                sp.label,
                sp.frames,
                pct(sp.face_found, sp.frames),
                if sp.label == "none" { "—".to_string() } else { pct(sp.top_right, sp.with_top) },
                top
            ));
        }
        if !self.commands.is_empty() {
            s.push_str("commands:\n");
            for c in &self.commands {
                s.push_str(&format!(
                    "  {:>6.2} s  {} → {}  (labelled {}): {}\n",
                    c.t_s, c.gesture, c.command, c.label, c.verdict
                ));
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Labels {
        let classes: Vec<String> = ["neutral", "smile", "frown"].map(String::from).to_vec();
        Labels::parse("0 2 frown\n2 4 other\n4 6 smile\n6 7 none\n", &classes, "t").unwrap()
    }

    fn cmd(t_s: f64, gesture: &str) -> EventRecord {
        EventRecord::Command { t_s, voted_s: t_s, gesture: gesture.into(), command: "X".into() }
    }

    #[test]
    fn commands_are_right_wrong_or_unintended_by_the_labels() {
        let frames: Vec<FrameRecord> = (0..210)
            .map(|i| {
                let t_s = i as f64 / 30.0;
                FrameRecord { t_s, face: !(6.0..6.9).contains(&t_s), top: (t_s < 6.0).then(|| "smile".to_string()) }
            })
            .collect();
        let events = vec![
            cmd(0.5, "frown"),
            cmd(1.0, "frown"),
            cmd(3.0, "smile"),
            cmd(3.9, "smile"),
            cmd(4.5, "frown"),
            EventRecord::FaceLost { t_s: 6.3 },
        ];
        let s = score(&labels(), &frames, &events);
        assert_eq!((s.right, s.wrong_class, s.unintended), (3, 1, 1), "{}", s.text());
        assert_eq!((s.gesture_spans, s.gesture_spans_hit), (2, 2));
        // 3.9 s is within the slack of the smile at 4 s: right, and the smile's latency is 0.
        assert_eq!(s.spans[2].latency_s, Some(0.0));
        assert_eq!(s.spans[0].latency_s, Some(0.5));
        assert!((s.spans[3].face_lost_s.unwrap() - 0.3).abs() < 1e-9);
        assert_eq!((s.faceless_frames, s.faceless_found), (30, 3));
        assert_eq!(s.spans[2].top_right, 60);
        assert_eq!(s.spans[1].top_right, 0, "on `other`, the right top class is neutral");
        assert!(s.text().contains("STOP after 300 ms"), "{}", s.text());
    }

    #[test]
    fn a_command_counts_for_the_span_whose_frames_decided_it() {
        let frames: Vec<FrameRecord> =
            (0..210).map(|i| FrameRecord { t_s: i as f64 / 30.0, face: true, top: None }).collect();
        // Decided at 5.9 s in the smile, sent at 6.4 s (after its confirmation wait): right,
        // its latency to the sending; decided at 6.4 s: after the span and its slack.
        let late = |voted_s| EventRecord::Command { t_s: 6.4, voted_s, gesture: "smile".into(), command: "X".into() };
        let s = score(&labels(), &frames, &[late(5.9)]);
        assert_eq!((s.right, s.unintended), (1, 0), "{}", s.text());
        assert!((s.spans[2].latency_s.unwrap() - 2.4).abs() < 1e-9);
        let s = score(&labels(), &frames, &[late(6.4)]);
        assert_eq!((s.right, s.unintended, s.gesture_spans_hit), (0, 1, 0), "{}", s.text());
    }

    #[test]
    fn a_missing_stop_is_said() {
        let frames: Vec<FrameRecord> =
            (0..210).map(|i| FrameRecord { t_s: i as f64 / 30.0, face: i < 180, top: None }).collect();
        let s = score(&labels(), &frames, &[]);
        assert_eq!(s.spans[3].face_lost_s, Some(f64::INFINITY));
        assert!(s.text().contains("no STOP"));
        assert!(s.text().contains("missed"));
    }
}
