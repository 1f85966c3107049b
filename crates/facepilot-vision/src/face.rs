//! The face front end: BlazeFace ([`crate::blazeface`]) on every frame, the tracked face kept
//! from frame to frame, and the square crop the model sees, placed and scaled from the eyes and
//! mouth the same way on every face, real or drawn.
//!
//! - **Where to look.** While a face is tracked, the detector looks at a square around it (the
//!   face fills about half of it, where the short-range model is surest), then, if the face is
//!   not there, at the whole frame. With no face tracked, the whole frame, and a face it is
//!   unsure of gets a second, closer look ([`FaceFinder::closer_look`]).
//! - **Which face.** The tracked one, as long as it was seen within `takeover_ms` (the face-lost
//!   time): another face in view takes over only once it is lost. A new track takes the largest
//!   face (the person nearest the camera) that the detector is surer of ([`START_SCORE`]).
//! - **No face, no box.** A frame where the tracked face is not found has no face; nothing is
//!   carried over, so the face-lost rule counts from the first frame without one.
//! - **Off the critical path.** While the face was in the last frame, the pipeline crops the
//!   new frame where the face was (the smoothed crop lags a frame behind anyway) and runs the
//!   detector once the frame's commands are out ([`FaceFinder::following`]); it looks first
//!   only when the last frame had no face.
//! - **The crop** is axis-aligned (the head's roll stays in it: the network reads `head_tilt`
//!   from it); its centre sits a fixed fraction of its side below the eyes' midpoint, its side is
//!   the mean of three estimates (from the eye distance, the eye–mouth distance and the box),
//!   each scaled to the framing of `facepilot gen`'s frames, measured with `facepilot bench
//!   detector` on 1,200 synthetic frames. It is smoothed over time: small moves (landmark noise)
//!   are damped, large ones followed at once; the scale, which only changes when the person
//!   moves nearer or further, is damped more.

use facepilot_gestures::Square;

use crate::blazeface::{BlazeFace, Detection, MOUTH};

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

    /// The box of a centre-and-side square.
    pub fn square(cx: f32, cy: f32, side: f32) -> Self {
        Self { x: cx - side / 2.0, y: cy - side / 2.0, w: side, h: side, score: 0.0 }
    }

    /// The box of a square.
    pub fn of(s: Square) -> Self {
        Self { x: s.x, y: s.y, w: s.side, h: s.side, score: 0.0 }
    }
}

/// The crop's side over the distance between the eyes, …
pub const SIDE_PER_EYES: f32 = 3.26;
/// … over the distance from the eyes' midpoint to the mouth, …
pub const SIDE_PER_MOUTH: f32 = 3.35;
/// … and over the detector's box side.
pub const SIDE_PER_BOX: f32 = 1.47;
/// How far below the eyes' midpoint the crop's centre sits (fraction of its side, along the
/// face's own vertical: it turns with the head's roll).
pub const CENTRE_BELOW_EYES: f32 = 0.082;

/// The detector's score a face needs to start a track (one already tracked needs only the
/// detector's own 0.5): on 24 people-free photographs (scikit-image's data images) the whole
/// frame's best false face scored 0.56 played as a video, 0.60 at the photograph's own size,
/// while real faces score 0.79 or more once tracked and 0.6–0.95 in a whole frame (those under
/// it get [`FaceFinder::closer_look`]).
pub const START_SCORE: f32 = 0.65;

/// The crop a detection calls for, before smoothing: centre and side.
pub fn aligned(d: &Detection) -> (f32, f32, f32) {
    let ((lx, ly), (rx, ry)) = d.eyes();
    let (ex, ey) = ((lx + rx) / 2.0, (ly + ry) / 2.0);
    let (mx, my) = d.keypoints[MOUTH];
    let eyes = ((rx - lx).powi(2) + (ry - ly).powi(2)).sqrt();
    let mouth = ((mx - ex).powi(2) + (my - ey).powi(2)).sqrt();
    let side = (eyes * SIDE_PER_EYES + mouth * SIDE_PER_MOUTH + d.face.w.max(d.face.h) * SIDE_PER_BOX) / 3.0;
    // The face's "down": perpendicular to the eye line.
    let roll = d.roll();
    let (dx, dy) = (-roll.sin(), roll.cos());
    (ex + dx * CENTRE_BELOW_EYES * side, ey + dy * CENTRE_BELOW_EYES * side, side)
}

/// The face found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Found {
    /// What the detector saw.
    pub detection: Detection,
    /// The model's crop (smoothed).
    pub crop: Square,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    /// Smoothed crop centre and side.
    cx: f32,
    cy: f32,
    side: f32,
    /// The last detection's box (to match the next frame's faces against).
    last: FaceBox,
    seen_us: u64,
}

/// Finds and follows one face from frame to frame (see the module's doc).
pub struct FaceFinder {
    detector: BlazeFace,
    track: Option<Track>,
    takeover_us: u64,
    /// Capture time of the frame last looked at.
    looked_us: Option<u64>,
    /// Detector runs on the last frame (1 or 2).
    pub views: u32,
}

impl FaceFinder {
    /// A finder whose tracked face gives way to another after `takeover_ms` unseen.
    pub fn new(takeover_ms: u64) -> Result<Self, String> {
        Ok(Self {
            detector: BlazeFace::new()?,
            track: None,
            takeover_us: takeover_ms * 1000,
            looked_us: None,
            views: 0,
        })
    }

    /// Capture time of the last frame with the tracked face, µs.
    pub fn last_seen_us(&self) -> Option<u64> {
        self.track.map(|t| t.seen_us)
    }

    /// Forgets the tracked face.
    pub fn reset(&mut self) {
        self.track = None;
        self.looked_us = None;
    }

    /// The crop of the tracked face when it was in the last frame looked at (the crop for the
    /// next frame, before the detector has seen it).
    pub fn following(&self) -> Option<Square> {
        self.track.filter(|t| Some(t.seen_us) == self.looked_us).map(|t| t.crop())
    }

    /// The tracked face in the RGB frame captured at `t_us`, or `None` when it is not there.
    pub fn find(&mut self, rgb: &[u8], w: usize, h: usize, t_us: u64) -> Option<Found> {
        self.views = 0;
        self.looked_us = Some(t_us);
        let live = self.track.filter(|t| t_us.saturating_sub(t.seen_us) <= self.takeover_us);
        let hit = match live {
            Some(t) => {
                let around = Square { x: t.cx - t.side, y: t.cy - t.side, side: 2.0 * t.side };
                self.views += 1;
                let near = self.detector.detect(rgb, w, h, around);
                match matching(&near, &t.last) {
                    Some(d) => Some(d),
                    None => {
                        self.views += 1;
                        matching(&self.detector.detect(rgb, w, h, Square::around(w, h)), &t.last)
                    }
                }
            }
            None => {
                self.views += 1;
                let all = self.detector.detect(rgb, w, h, Square::around(w, h));
                let sure = all
                    .iter()
                    .filter(|d| d.face.score >= START_SCORE)
                    .max_by(|a, b| (a.face.w * a.face.h).total_cmp(&(b.face.w * b.face.h)))
                    .copied();
                sure.or_else(|| {
                    let unsure = all.first()?;
                    self.views += 1;
                    self.closer_look(rgb, w, h, unsure)
                })
            }
        };
        let d = hit?;
        let (cx, cy, side) = aligned(&d);
        let t = match live {
            Some(prev) => {
                // Damp what is within landmark noise (a few % of the side), follow the rest.
                let moved = ((cx - prev.cx).powi(2) + (cy - prev.cy).powi(2)).sqrt() / prev.side;
                let a = (moved / 0.08).clamp(0.3, 1.0);
                let grown = (side / prev.side - 1.0).abs();
                let b = (grown / 0.25).clamp(0.15, 1.0);
                Track {
                    cx: prev.cx + a * (cx - prev.cx),
                    cy: prev.cy + a * (cy - prev.cy),
                    side: prev.side + b * (side - prev.side),
                    last: d.face,
                    seen_us: t_us,
                }
            }
            None => Track { cx, cy, side, last: d.face, seen_us: t_us },
        };
        self.track = Some(t);
        Some(Found { detection: d, crop: t.crop() })
    }
}

impl FaceFinder {
    /// A second look at a face the whole frame's view was unsure of (the detector's 0.5 up to
    /// [`START_SCORE`]), in the square a tracked face is looked for in (twice its crop, where the
    /// short-range model is surest): the same face, found there at `START_SCORE` or more, starts
    /// a track. A face cut by the frame's edge as it comes into view scores 0.59–0.65 in the
    /// whole frame and 0.70–0.90 up close; the false faces of the people-free photographs
    /// (0.58 and 0.60 in the whole frame) are not found up close at all.
    fn closer_look(&mut self, rgb: &[u8], w: usize, h: usize, unsure: &Detection) -> Option<Detection> {
        let (cx, cy, side) = aligned(unsure);
        let near = self.detector.detect(rgb, w, h, Square { x: cx - side, y: cy - side, side: 2.0 * side });
        matching(&near, &unsure.face).filter(|d| d.face.score >= START_SCORE)
    }
}

impl Track {
    fn crop(&self) -> Square {
        Square { x: self.cx - self.side / 2.0, y: self.cy - self.side / 2.0, side: self.side }
    }
}

/// The detection in `found` that is the face last seen at `last` (a tracked face, or one looked
/// at again): the one overlapping that box most, if enough.
pub fn matching(found: &[Detection], last: &FaceBox) -> Option<Detection> {
    found
        .iter()
        .map(|d| (d.face.iou(last), d))
        .filter(|(iou, _)| *iou >= 0.25)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, d)| *d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(eyes: ((f32, f32), (f32, f32)), mouth: (f32, f32), side: f32) -> Detection {
        let mut keypoints = [(0.0, 0.0); 6];
        keypoints[0] = eyes.0;
        keypoints[1] = eyes.1;
        keypoints[MOUTH] = mouth;
        Detection { face: FaceBox { x: 0.0, y: 0.0, w: side, h: side, score: 0.9 }, keypoints }
    }

    #[test]
    fn the_crop_sits_below_the_eyes_and_turns_with_the_roll() {
        // Level eyes 30 px apart, the mouth 30 px below: the crop is ~98 px, centred 8 px below.
        let (cx, cy, side) = aligned(&det(((85.0, 100.0), (115.0, 100.0)), (100.0, 130.0), 66.0));
        assert!((side - 97.8).abs() < 1.0, "{side}");
        assert!((cx - 100.0).abs() < 1e-3 && (cy - 100.0 - CENTRE_BELOW_EYES * side).abs() < 1e-3, "{cx} {cy}");
        // Rolled by 30°, about the eyes' midpoint: the same side, the centre turned with it.
        let r = 30f32.to_radians();
        let turn = |x: f32, y: f32| {
            (
                100.0 + (x - 100.0) * r.cos() - (y - 100.0) * r.sin(),
                100.0 + (x - 100.0) * r.sin() + (y - 100.0) * r.cos(),
            )
        };
        let (cx2, cy2, side2) = aligned(&det((turn(85.0, 100.0), turn(115.0, 100.0)), turn(100.0, 130.0), 66.0));
        assert!((side2 - side).abs() < 0.5);
        let want = turn(100.0, 100.0 + CENTRE_BELOW_EYES * side);
        assert!((cx2 - want.0).abs() < 0.5 && (cy2 - want.1).abs() < 0.5, "{cx2} {cy2} vs {want:?}");
    }

    #[test]
    fn only_an_overlapping_face_continues_a_track() {
        let last = FaceBox { x: 100.0, y: 100.0, w: 50.0, h: 50.0, score: 0.9 };
        let mut a = det(((0.0, 0.0), (1.0, 0.0)), (0.0, 1.0), 50.0);
        a.face = FaceBox { x: 105.0, y: 102.0, ..last };
        let mut b = a;
        b.face.x = 300.0;
        assert_eq!(matching(&[b, a], &last), Some(a));
        assert_eq!(matching(&[b], &last), None);
    }
}
