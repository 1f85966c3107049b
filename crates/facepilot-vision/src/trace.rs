//! A per-frame trace of the recognizer, as CSV, for tuning a bindings profile by eye or by
//! script: when the face was there, what the actor was doing (synthetic sources), every class's
//! probability and the events the frame caused.

use std::path::{Path, PathBuf};

use facepilot_model::infer::argmax;

use crate::events::Event;
use crate::pipeline::FrameOutput;
use crate::source::{Frame, SourceError};

/// Writes `frame,t_ms,performing,face,top,<class…>,event` rows.
pub struct Trace {
    out: csv::Writer<std::fs::File>,
    path: PathBuf,
    first_us: Option<u64>,
    classes: Vec<String>,
}

impl Trace {
    /// Creates `path` with a header for `classes` (logit order).
    pub fn create(path: &Path, classes: &[String]) -> Result<Self, SourceError> {
        let mut out = csv::Writer::from_path(path).map_err(|e| csv_err(path, e))?;
        let header = ["frame", "t_ms", "performing", "face", "top"]
            .into_iter()
            .chain(classes.iter().map(String::as_str))
            .chain(["event"]);
        out.write_record(header).map_err(|e| csv_err(path, e))?;
        Ok(Self { out, path: path.to_path_buf(), first_us: None, classes: classes.to_vec() })
    }

    /// Appends one frame; `performing` is the index of the synthetic actor's gesture under way.
    pub fn write(&mut self, frame: &Frame, out: &FrameOutput) -> Result<(), SourceError> {
        let first = *self.first_us.get_or_insert(frame.captured_at_us);
        let t_ms = frame.captured_at_us.saturating_sub(first) as f64 / 1e3;
        let performing = frame.truth.as_ref().and_then(|t| t.performing).map(|i| i.to_string()).unwrap_or_default();
        let (top, probs) = match &out.probabilities {
            Some(p) => (
                self.classes.get(argmax(p)).cloned().unwrap_or_default(),
                p.iter().map(|v| format!("{v:.4}")).collect(),
            ),
            // The window is not full yet: empty cells.
            None => (String::new(), vec![String::new(); self.classes.len()]),
        };
        let events: Vec<String> = out
            .events
            .iter()
            .map(|e| match e {
                Event::Gesture { gesture, .. } => gesture.clone(),
                Event::FaceLost { .. } => "FACE_LOST".into(),
                Event::FaceBack { .. } => "FACE_BACK".into(),
                Event::EmergencyStop { .. } => "EMERGENCY_STOP".into(),
            })
            .collect();
        let row =
            [frame.index.to_string(), format!("{t_ms:.1}"), performing, u8::from(out.face.is_some()).to_string(), top]
                .into_iter()
                .chain(probs)
                .chain([events.join(" ")]);
        self.out.write_record(row).map_err(|e| csv_err(&self.path, e))
    }

    /// Writes what is buffered.
    pub fn flush(&mut self) -> Result<(), SourceError> {
        self.out.flush().map_err(|e| SourceError::Io { path: self.path.clone(), message: e.to_string() })
    }
}

fn csv_err(path: &Path, e: csv::Error) -> SourceError {
    SourceError::Io { path: path.to_path_buf(), message: e.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_have_one_cell_per_header_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        let classes = vec!["neutral".to_string(), "smile".to_string()];
        let mut t = Trace::create(&path, &classes).unwrap();
        let frame = Frame { rgb: vec![], width: 0, height: 0, index: 0, captured_at_us: 1_000, truth: None };
        let mut out = FrameOutput {
            index: 0,
            captured_at_us: 1_000,
            face: None,
            detection: None,
            probabilities: None,
            events: vec![],
            crop: None,
            processing_us: 0,
            background_us: 0,
            calibrating: false,
            calibrated: None,
        };
        t.write(&frame, &out).unwrap();
        out.probabilities = Some(vec![0.25, 0.75]);
        out.events = vec![Event::FaceLost { captured_at_us: 1_000 }];
        t.write(&Frame { index: 1, captured_at_us: 34_333, ..frame }, &out).unwrap();
        t.flush().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
        assert_eq!(rows[0], ["frame", "t_ms", "performing", "face", "top", "neutral", "smile", "event"]);
        assert!(rows.iter().all(|r| r.len() == rows[0].len()), "{text}");
        assert_eq!(rows[2], ["1", "33.3", "", "0", "smile", "0.2500", "0.7500", "FACE_LOST"]);
    }
}
