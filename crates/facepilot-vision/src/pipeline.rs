//! One frame through the whole recognizer: face (detector every few frames, tracker between),
//! crop, streaming recognizer, event stage.

use std::time::Instant;

use facepilot_model::{Gba, GbaConfig};
use facepilot_protocol::bindings::Profile;

use crate::calibrate::{Adjustment, Calibration};
use crate::events::{Event, EventEngine};
use crate::face::CROP_PER_BOX;
use crate::face::{FaceBox, FaceDetector, Tracker, face_crop};
use crate::source::Frame;
use crate::stream::StreamingRecognizer;

/// Where the face box comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaceMode {
    /// The SeetaFace detector every `every` frames (every frame while no face is tracked).
    Detector {
        /// Frames between detections.
        every: u64,
    },
    /// The source's ground truth (synthetic frames); falls back to the detector without it.
    Truth,
}

/// What one frame produced.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// Frame number.
    pub index: u64,
    /// Capture time, µs.
    pub captured_at_us: u64,
    /// The tracked face.
    pub face: Option<FaceBox>,
    /// Whether the detector ran on this frame, and what it found.
    pub detection: Option<Option<FaceBox>>,
    /// Class probabilities of the window ending here.
    pub probabilities: Option<Vec<f32>>,
    /// Events the frame caused.
    pub events: Vec<Event>,
    /// The model's input crop (RGB, `size × size`).
    pub crop: Option<Vec<u8>>,
    /// Time spent on this frame (face, crop, recognizer, events), µs.
    pub processing_us: u64,
    /// Time the recognizer's worker spent on the frame before (the extra views of
    /// `flip_average` and `zoom_view`, off this thread), µs; 0 without one.
    pub background_us: u64,
    /// Whether the user's calibration is still under way (no gesture fires meanwhile).
    pub calibrating: bool,
    /// On the frame that ended the calibration: what it changed.
    pub calibrated: Option<Vec<Adjustment>>,
}

/// The recognizer as a whole.
pub struct Pipeline {
    detector: FaceDetector,
    mode: FaceMode,
    tracker: Tracker,
    recognizer: StreamingRecognizer,
    events: EventEngine,
    classes: Vec<String>,
    keep_crop: bool,
    calibration: Option<Calibration>,
}

impl Pipeline {
    /// A pipeline for a trained network and a bindings profile.
    pub fn new(config: GbaConfig, net: &Gba, profile: &Profile, mode: FaceMode) -> Result<Self, String> {
        let classes = config.classes();
        Ok(Self {
            detector: FaceDetector::new()?,
            mode,
            tracker: Tracker::default(),
            events: EventEngine::new(profile, &classes),
            recognizer: StreamingRecognizer::new(config, net),
            classes,
            keep_crop: false,
            calibration: None,
        })
    }

    /// Starts with `seconds` of calibration on the user's resting face (see [`crate::calibrate`]):
    /// no gesture fires until it is over. 0 skips it.
    pub fn calibrate(mut self, seconds: f64) -> Self {
        self.calibration = (seconds > 0.0).then(|| Calibration::new(seconds, self.classes.len()));
        self
    }

    /// Keep each frame's crop in its output (for a GUI or a recording).
    pub fn keep_crops(mut self, yes: bool) -> Self {
        self.keep_crop = yes;
        self
    }

    /// Class names in probability order.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    /// The per-class thresholds of the event stage.
    pub fn thresholds(&self) -> &[f32] {
        self.events.thresholds()
    }

    /// Lets the recognizer's background work on the last frame start (the extra views, with
    /// `flip_average` or `zoom_view`): call it once the frame's commands are sent, so that it does
    /// not delay them.
    pub fn frame_done(&mut self) {
        self.recognizer.flush();
    }

    /// Runs one frame.
    pub fn process(&mut self, f: &Frame) -> FrameOutput {
        let t0 = Instant::now();
        let t = f.captured_at_us;
        let mut detection = None;
        let truth = match (self.mode, &f.truth) {
            (FaceMode::Truth, Some(tr)) => Some(FaceBox::square(tr.face.0, tr.face.1, tr.face.2 / CROP_PER_BOX)),
            _ => None,
        };
        if let Some(b) = truth {
            self.tracker.update(Some(b), t);
        } else {
            let every = match self.mode {
                FaceMode::Detector { every } => every.max(1),
                FaceMode::Truth => 1,
            };
            let tracked = !self.tracker.lost(t, 100);
            if !tracked || f.index.is_multiple_of(every) {
                let found = self.detector.detect(&f.rgb, f.width, f.height).into_iter().next();
                self.tracker.update(found, t);
                detection = Some(found);
            }
        }
        let mut events: Vec<Event> = self.events.on_face(self.tracker.last_seen_us, t).into_iter().collect();
        let face = if self.events.face_is_lost() { None } else { self.tracker.face() };
        let mut probabilities = None;
        let mut crop_out = None;
        let mut calibrated = None;
        match face {
            Some(b) => {
                let size = self.recognizer.config().image_size;
                let crop = face_crop(&f.rgb, f.width, f.height, &b, size);
                probabilities = self.recognizer.push(&crop);
                match (&probabilities, self.calibration.as_mut()) {
                    (Some(p), Some(c)) => {
                        if c.observe(p, t) {
                            let (thresholds, changes) =
                                c.adjust(&self.classes, self.events.thresholds(), self.events.neutral());
                            self.events.set_thresholds(thresholds);
                            self.calibration = None;
                            calibrated = Some(changes);
                        }
                    }
                    (Some(p), None) => events.extend(self.events.on_probabilities(p, t, f.index)),
                    (None, _) => {}
                }
                if self.keep_crop {
                    crop_out = Some(crop);
                }
            }
            None => self.recognizer.reset(),
        }
        let background_us = if face.is_some() { self.recognizer.background_us() } else { 0 };
        FrameOutput {
            index: f.index,
            captured_at_us: t,
            face,
            detection,
            probabilities,
            events,
            crop: crop_out,
            processing_us: t0.elapsed().as_micros() as u64,
            background_us,
            calibrating: self.calibration.is_some(),
            calibrated,
        }
    }
}
