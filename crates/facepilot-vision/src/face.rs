//! Face detection (rustface: the SeetaFace funnel-structured cascade, BSD-2, model embedded —
//! see `assets/SEETAFACE-LICENSE`) on a downscaled grey frame, a tracker that smooths the box
//! between detections, and the square crop the model sees.

use std::io::Cursor;

use facepilot_gestures::{Square, crop_resize};

/// SeetaFace's frontal detection model, shipped with the rustface crate (BSD-2).
static SEETA_MODEL: &[u8] = include_bytes!("../assets/seeta_fd_frontal_v1.0.bin");

/// How much larger than the detector's face box the model's crop is (side ratio), and how far
/// below the box centre the crop centre sits (fraction of the box side): the framing of
/// `facepilot gen`'s frames, measured on synthetic faces (`facepilot bench detector`).
pub const CROP_PER_BOX: f32 = 1.35;
/// See [`CROP_PER_BOX`].
pub const CROP_DROP: f32 = -0.028;

/// A face box in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceBox {
    /// Left.
    pub x: f32,
    /// Top.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
    /// Detector score (higher is surer).
    pub score: f32,
}

impl FaceBox {
    /// Centre.
    pub fn centre(&self) -> (f32, f32) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }

    /// Intersection over union with `o`.
    pub fn iou(&self, o: &FaceBox) -> f32 {
        let ix = (self.x + self.w).min(o.x + o.w) - self.x.max(o.x);
        let iy = (self.y + self.h).min(o.y + o.h) - self.y.max(o.y);
        let inter = ix.max(0.0) * iy.max(0.0);
        let union = self.w * self.h + o.w * o.h - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// The square the model's crop takes around this face.
    pub fn crop(&self) -> Square {
        let (cx, cy) = self.centre();
        let side = self.w.max(self.h) * CROP_PER_BOX;
        let cy = cy + CROP_DROP * self.h;
        Square { x: cx - side / 2.0, y: cy - side / 2.0, side }
    }

    /// The box of a centre-and-side square.
    pub fn square(cx: f32, cy: f32, side: f32) -> Self {
        Self { x: cx - side / 2.0, y: cy - side / 2.0, w: side, h: side, score: 0.0 }
    }
}

/// The SeetaFace detector.
pub struct FaceDetector {
    inner: Box<dyn rustface::Detector>,
    /// Frames are shrunk so their longer side is at most this before detection.
    pub max_side: usize,
}

impl FaceDetector {
    /// Loads the embedded model.
    pub fn new() -> Result<Self, String> {
        Self::with_threshold(2.0)
    }

    /// Loads the embedded model with a score threshold (SeetaFace suggests 0.95, 2.8, 4.5).
    pub fn with_threshold(score: f64) -> Result<Self, String> {
        let model = rustface::read_model(Cursor::new(SEETA_MODEL)).map_err(|e| format!("SeetaFace model: {e}"))?;
        let mut inner = rustface::create_detector_with_model(model);
        inner.set_min_face_size(20);
        inner.set_score_thresh(score.max(0.01));
        inner.set_pyramid_scale_factor(0.8);
        inner.set_slide_window_step(4, 4);
        Ok(Self { inner, max_side: 320 })
    }

    /// Faces in an RGB frame, best first.
    pub fn detect(&mut self, rgb: &[u8], w: usize, h: usize) -> Vec<FaceBox> {
        if w < 20 || h < 20 || rgb.len() < w * h * 3 {
            return Vec::new();
        }
        let k = (w.max(h) as f32 / self.max_side as f32).max(1.0);
        let (gw, gh) = ((w as f32 / k).round() as usize, (h as f32 / k).round() as usize);
        let mut grey = vec![0u8; gw * gh];
        for y in 0..gh {
            for x in 0..gw {
                let (sx, sy) = (((x as f32 + 0.5) * k) as usize, ((y as f32 + 0.5) * k) as usize);
                let p = &rgb[(sy.min(h - 1) * w + sx.min(w - 1)) * 3..][..3];
                grey[y * gw + x] = ((p[0] as u32 * 77 + p[1] as u32 * 150 + p[2] as u32 * 29) >> 8) as u8;
            }
        }
        if gw < 20 || gh < 20 {
            return Vec::new();
        }
        let mut faces: Vec<FaceBox> = self
            .inner
            .detect(&rustface::ImageData::new(&grey, gw as u32, gh as u32))
            .into_iter()
            .map(|f| {
                let b = f.bbox();
                FaceBox {
                    x: b.x() as f32 * k,
                    y: b.y() as f32 * k,
                    w: b.width() as f32 * k,
                    h: b.height() as f32 * k,
                    score: f.score() as f32,
                }
            })
            .collect();
        faces.sort_by(|a, b| b.score.total_cmp(&a.score));
        faces
    }
}

/// Smooths the face box between detections and says when the face was last seen.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    state: Option<(f32, f32, f32)>,
    /// Capture time of the last frame with a face, µs.
    pub last_seen_us: Option<u64>,
}

impl Tracker {
    /// Takes a detection (or its absence) of the frame captured at `t_us`.
    pub fn update(&mut self, face: Option<FaceBox>, t_us: u64) {
        let Some(f) = face else { return };
        let (cx, cy) = f.centre();
        let side = f.w.max(f.h);
        self.state = Some(match self.state {
            // A jump (another face, a fast move) resets; small moves are smoothed.
            Some((px, py, ps)) if ((cx - px).powi(2) + (cy - py).powi(2)).sqrt() < ps * 0.5 => {
                let a = 0.6;
                (px + a * (cx - px), py + a * (cy - py), ps + a * (side - ps))
            }
            _ => (cx, cy, side),
        });
        self.last_seen_us = Some(t_us);
    }

    /// The smoothed face box.
    pub fn face(&self) -> Option<FaceBox> {
        self.state.map(|(cx, cy, s)| FaceBox::square(cx, cy, s))
    }

    /// Whether no face has been seen for longer than `lost_ms` at `now_us`.
    pub fn lost(&self, now_us: u64, lost_ms: u64) -> bool {
        match self.last_seen_us {
            Some(t) => now_us.saturating_sub(t) > lost_ms * 1000,
            None => true,
        }
    }
}

/// The model's input from a frame and a face: the crop, resized to `size`.
pub fn face_crop(rgb: &[u8], w: usize, h: usize, face: &FaceBox, size: usize) -> Vec<u8> {
    crop_resize(rgb, w, h, face.crop(), size)
}
