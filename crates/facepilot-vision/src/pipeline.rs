//! One frame through the whole recognizer: face (BlazeFace and the tracked face, or the
//! synthetic frames' truth), crop, the networks that read it ([`crate::reader`]: the model's,
//! and its partner's if it has one), event stage.

use std::time::Instant;

use facepilot_model::folder::Partner;
use facepilot_model::{Gba, GbaConfig};
use facepilot_protocol::bindings::Profile;

use facepilot_gestures::{Square, crop_resize};

use crate::blazeface::Detection;
use crate::calibrate::{Adjustment, Calibration};
use crate::events::{Event, EventEngine};
use crate::face::{FaceBox, FaceFinder};
use crate::reader::Reader;
use crate::source::Frame;

/// Where the face box comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaceMode {
    /// The face front end ([`crate::face`]): BlazeFace on every frame, the tracked face, the
    /// crop from its eyes and mouth. What a camera user gets.
    Detector,
    /// The source's ground truth (synthetic frames: the crop their training frames have);
    /// falls back to the detector without it.
    Truth,
}

/// What one frame produced.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// Frame number.
    pub index: u64,
    /// Capture time, µs.
    pub captured_at_us: u64,
    /// The model's crop around the tracked face (`None`: no face in this frame, or lost).
    pub face: Option<FaceBox>,
    /// What the detector found of the tracked face (`None` with the true face box too).
    pub detection: Option<Detection>,
    /// Class probabilities of the window ending here.
    pub probabilities: Option<Vec<f32>>,
    /// Events the frame caused.
    pub events: Vec<Event>,
    /// The model's input crop (RGB, `size × size`).
    pub crop: Option<Vec<u8>>,
    /// Time spent on this frame (face, crop, recognizer, events), µs.
    pub processing_us: u64,
    /// Time the recognizer's workers spent on the frame before (the extra views of
    /// `flip_average` and `zoom_view`, the partner's reading; off this thread), µs; 0 without.
    pub background_us: u64,
    /// Whether the user's calibration is still under way (no gesture fires meanwhile).
    pub calibrating: bool,
    /// On the frame that ended the calibration: what it changed.
    pub calibrated: Option<Vec<Adjustment>>,
}

/// The recognizer as a whole.
pub struct Pipeline {
    finder: FaceFinder,
    mode: FaceMode,
    /// With the true face box: the last frame that had one.
    truth_seen_us: Option<u64>,
    /// The last frame was cropped where the face had been, its detection left to
    /// [`Pipeline::frame_done`].
    awaiting_detection: bool,
    /// The caller calls [`Pipeline::frame_done`] after each frame (so detection can wait).
    done_after_frames: bool,
    recognizer: Reader,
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
            finder: FaceFinder::new(profile.events.face_lost_ms)?,
            mode,
            truth_seen_us: None,
            awaiting_detection: false,
            done_after_frames: false,
            events: EventEngine::new(profile, &classes),
            recognizer: Reader::new(config, net)?,
            classes,
            keep_crop: false,
            calibration: None,
        })
    }

    /// Reads each crop with the partner that the model's config names too, the two readings
    /// fused (`facepilot_model::folder::load_partner` loads it; `None`: the model alone).
    pub fn with_partner(mut self, partner: Option<&Partner>) -> Result<Self, String> {
        self.recognizer = self.recognizer.with_partner(partner)?;
        Ok(self)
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

    /// Finishes the last frame once its commands are sent, so that this does not delay them:
    /// the detector's look at it, when [`Pipeline::process`] cropped it where the face had
    /// been (a frame where the face turns out to be gone then loses its face in `out`), and the
    /// recognizer's background work (the extra views, with `flip_average` or `zoom_view`).
    pub fn frame_done(&mut self, f: &Frame, out: &mut FrameOutput) {
        let t0 = Instant::now();
        self.done_after_frames = true;
        // The extra views first: they run on the recognizer's worker while the detector runs here.
        self.recognizer.flush();
        if std::mem::take(&mut self.awaiting_detection) {
            let found = self.finder.find(&f.rgb, f.width, f.height, f.captured_at_us);
            out.detection = found.map(|d| d.detection);
            if found.is_none() {
                out.face = None;
            }
        }
        out.processing_us += t0.elapsed().as_micros() as u64;
    }

    /// Runs one frame.
    pub fn process(&mut self, f: &Frame) -> FrameOutput {
        let t0 = Instant::now();
        let t = f.captured_at_us;
        let mut detection = None;
        let crop = match (self.mode, &f.truth) {
            (FaceMode::Truth, Some(tr)) => {
                self.truth_seen_us = Some(t);
                let (cx, cy, side) = tr.face;
                Some(Square { x: cx - side / 2.0, y: cy - side / 2.0, side })
            }
            _ => {
                // A caller that skipped `frame_done` gets the detector first from now on.
                self.done_after_frames &= !std::mem::take(&mut self.awaiting_detection);
                match self.finder.following().filter(|_| self.done_after_frames) {
                    Some(crop) => {
                        self.awaiting_detection = true;
                        Some(crop)
                    }
                    None => {
                        let found = self.finder.find(&f.rgb, f.width, f.height, t);
                        detection = found.map(|d| d.detection);
                        found.map(|d| d.crop)
                    }
                }
            }
        };
        let last_seen = if self.truth_seen_us.is_some() { self.truth_seen_us } else { self.finder.last_seen_us() };
        let mut events: Vec<Event> = self.events.on_face(last_seen, t).into_iter().collect();
        // No face in this frame: nothing goes to the recognizer (its window waits); once the
        // face counts as lost, the window starts again.
        let crop = if self.events.face_is_lost() { None } else { crop };
        let face = crop.map(FaceBox::of);
        let mut probabilities = None;
        let mut crop_out = None;
        let mut calibrated = None;
        match crop {
            Some(square) => {
                let size = self.recognizer.config().image_size;
                let crop = crop_resize(&f.rgb, f.width, f.height, square, size);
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
            None if self.events.face_is_lost() => self.recognizer.reset(),
            None => {}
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
