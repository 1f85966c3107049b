//! What the recognizer is doing right now, shared with a window: the live frame and face box,
//! the class probabilities and thresholds, the command log with its acks, the link, FPS and
//! detection delay. The real-time loop writes it once per frame; a GUI reads it at its own rate.
//! A plain mutex: both sides hold it for microseconds.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::face::FaceBox;
use crate::stop_button::StopButton;

/// How many command log entries are kept.
pub const LOG_LINES: usize = 200;
/// Frames the FPS and delay figures average over.
const RECENT: usize = 60;

/// The latest frame, as captured.
#[derive(Debug, Clone, Default)]
pub struct LiveFrame {
    /// Frame number.
    pub index: u64,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Interleaved RGB.
    pub rgb: Vec<u8>,
}

/// What became of a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandStatus {
    /// Sent, no ack yet.
    Pending,
    /// The robot executed it; round trip in ms.
    Executed(f64),
    /// The robot refused it; round trip in ms.
    Refused(f64),
    /// The link gave up on it.
    Dropped,
}

/// One line of the command log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Seconds since the loop started.
    pub t_s: f64,
    /// Sequence number on the link.
    pub seq: u64,
    /// The gesture that asked for it (`None`: the face-lost rule).
    pub gesture: Option<String>,
    /// Its probability.
    pub probability: f32,
    /// The command, as on the wire.
    pub command: String,
    /// What became of it.
    pub status: CommandStatus,
}

/// Everything a recognizer window shows.
#[derive(Debug, Clone, Default)]
pub struct MonitorState {
    /// Where the frames come from.
    pub source: String,
    /// Class names, in probability order.
    pub classes: Vec<String>,
    /// Per-class event thresholds, in the same order.
    pub thresholds: Vec<f32>,
    /// The latest frame.
    pub frame: Option<LiveFrame>,
    /// The tracked face in it.
    pub face: Option<FaceBox>,
    /// The face-lost rule holds (the robot was told to stop).
    pub face_lost: bool,
    /// The user's resting face is being calibrated (no gesture fires yet).
    pub calibrating: bool,
    /// Class probabilities of the latest window.
    pub probabilities: Option<Vec<f32>>,
    /// Recent commands, oldest first.
    pub log: VecDeque<LogEntry>,
    /// The link's state in words.
    pub link: String,
    /// Frames per second over the last couple of seconds.
    pub fps: f64,
    /// Capture → command sent, last command, ms.
    pub detection_delay_ms: Option<f64>,
    /// Recognizer time per frame, mean of the recent frames, ms.
    pub recognizer_ms: f64,
    /// The loop has ended (with its summary line, if any).
    pub finished: Option<String>,
    /// An enrollment's prompt now ("smile — NOW, and hold it"), shown big.
    pub prompt: Option<String>,
    /// An enrollment's progress, 0–1.
    pub progress: Option<f32>,
    recent_capture_us: VecDeque<u64>,
    recent_processing_us: VecDeque<u64>,
}

impl MonitorState {
    /// Records one processed frame.
    pub fn on_frame(&mut self, frame: LiveFrame, captured_at_us: u64, processing_us: u64) {
        self.frame = Some(frame);
        push_recent(&mut self.recent_capture_us, captured_at_us);
        push_recent(&mut self.recent_processing_us, processing_us);
        if let (Some(first), Some(last)) = (self.recent_capture_us.front(), self.recent_capture_us.back())
            && last > first
        {
            self.fps = (self.recent_capture_us.len() - 1) as f64 * 1e6 / (last - first) as f64;
        }
        let n = self.recent_processing_us.len().max(1);
        self.recognizer_ms = self.recent_processing_us.iter().sum::<u64>() as f64 / n as f64 / 1e3;
    }

    /// Records a command sent.
    pub fn on_sent(&mut self, entry: LogEntry, delay_ms: f64) {
        self.detection_delay_ms = Some(delay_ms);
        if self.log.len() == LOG_LINES {
            self.log.pop_front();
        }
        self.log.push_back(entry);
    }

    /// Records what became of command `seq`.
    pub fn on_outcome(&mut self, seq: u64, status: CommandStatus) {
        if let Some(e) = self.log.iter_mut().rev().find(|e| e.seq == seq) {
            e.status = status;
        }
    }

    /// The most probable class and its probability.
    pub fn top(&self) -> Option<(&str, f32)> {
        let p = self.probabilities.as_ref()?;
        let (i, v) = p.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
        Some((self.classes.get(i).map(String::as_str).unwrap_or("?"), *v))
    }
}

fn push_recent(q: &mut VecDeque<u64>, v: u64) {
    if q.len() == RECENT {
        q.pop_front();
    }
    q.push_back(v);
}

/// A shared [`MonitorState`], plus a stop request from the window back to the loop and the
/// window's emergency STOP button.
#[derive(Debug, Clone, Default)]
pub struct Monitor {
    state: Arc<Mutex<MonitorState>>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    stop_button: StopButton,
}

impl Monitor {
    /// A monitor for a recognizer with these classes and thresholds.
    pub fn new(source: &str, classes: &[String], thresholds: &[f32]) -> Self {
        let m = Self::default();
        {
            let mut s = m.lock();
            s.source = source.to_string();
            s.classes = classes.to_vec();
            s.thresholds = thresholds.to_vec();
            s.link = "connecting".into();
        }
        m
    }

    /// The state, locked. A writer that panicked leaves it readable.
    pub fn lock(&self) -> MutexGuard<'_, MonitorState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Asks the loop to end (the window closed).
    pub fn request_stop(&self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// Whether the window asked the loop to end.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The window's STOP button (give the loop the same one).
    pub fn stop_button(&self) -> StopButton {
        self.stop_button.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(seq: u64) -> LogEntry {
        LogEntry {
            t_s: seq as f64,
            seq,
            gesture: Some("smile".into()),
            probability: 0.9,
            command: "FWD".into(),
            status: CommandStatus::Pending,
        }
    }

    #[test]
    fn fps_and_recognizer_time_come_from_recent_frames() {
        let mut s = MonitorState::default();
        for i in 0..31u64 {
            s.on_frame(LiveFrame::default(), i * 33_333, 2_000);
        }
        assert!((s.fps - 30.0).abs() < 0.1, "fps {}", s.fps);
        assert!((s.recognizer_ms - 2.0).abs() < 1e-9);
    }

    #[test]
    fn the_log_is_bounded_and_acks_find_their_line() {
        let mut s = MonitorState::default();
        for seq in 0..(LOG_LINES as u64 + 5) {
            s.on_sent(entry(seq), 3.0);
        }
        assert_eq!(s.log.len(), LOG_LINES);
        assert_eq!(s.log.front().unwrap().seq, 5);
        s.on_outcome(100, CommandStatus::Executed(0.4));
        assert_eq!(s.log.iter().find(|e| e.seq == 100).unwrap().status, CommandStatus::Executed(0.4));
        s.on_outcome(1, CommandStatus::Dropped); // long gone: ignored
    }

    #[test]
    fn top_class_is_the_most_probable() {
        let mut s = MonitorState { classes: vec!["a".into(), "b".into()], ..Default::default() };
        assert!(s.top().is_none());
        s.probabilities = Some(vec![0.2, 0.8]);
        assert_eq!(s.top(), Some(("b", 0.8)));
    }
}
