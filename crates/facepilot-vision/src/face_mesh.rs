//! MediaPipe's face mesh (Apache-2.0; `face_landmark.tflite` from the npm package
//! `@mediapipe/face_mesh` 0.4.1657299874, embedded: see `assets/FACE_MESH-NOTICE`), run by our
//! own forward pass ([`net`], weights read from the TFLite file by [`tflite`]): 468 points of a
//! face and a face flag, from a square 192 × 192 view around a face that a detector found.
//!
//! Its points are a geometry that real and drawn faces share, which a network that has only seen
//! drawn faces cannot give: docs/research/face-mesh.md measures, on the shared real faces, how
//! five of its ratios ([`Ratios`]) read their gestures.

pub mod net;
pub mod tflite;

use facepilot_gestures::Square;

use crate::blazeface::sample_square;

/// The model, exactly as the npm package's packed assets hold it (SHA-256 `c603fa61…26d1`).
pub(crate) static MODEL: &[u8] = include_bytes!("../assets/face_landmark.tflite");

pub use net::{INPUT, POINTS};

/// Points of the mesh by MediaPipe's numbering; "left" and "right" are the image's.
pub mod point {
    /// The outer corner of the eye on the image's left.
    pub const EYE_OUTER_LEFT: usize = 33;
    /// The outer corner of the eye on the image's right.
    pub const EYE_OUTER_RIGHT: usize = 263;
    /// The mouth's corners, image left and right.
    pub const MOUTH_LEFT: usize = 61;
    /// See [`MOUTH_LEFT`].
    pub const MOUTH_RIGHT: usize = 291;
    /// The middle of the upper lip's inner edge.
    pub const LIP_INNER_UPPER: usize = 13;
    /// The middle of the lower lip's inner edge.
    pub const LIP_INNER_LOWER: usize = 14;
    /// The upper and lower lids' middles of the eye on the image's left.
    pub const LID_UPPER_LEFT: usize = 159;
    /// See [`LID_UPPER_LEFT`].
    pub const LID_LOWER_LEFT: usize = 145;
    /// The upper and lower lids' middles of the eye on the image's right.
    pub const LID_UPPER_RIGHT: usize = 386;
    /// See [`LID_UPPER_RIGHT`].
    pub const LID_LOWER_RIGHT: usize = 374;
    /// The brows' middles, image left and right.
    pub const BROW_LEFT: usize = 105;
    /// See [`BROW_LEFT`].
    pub const BROW_RIGHT: usize = 334;
}

/// One face's mesh, in frame pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// x, y in frame pixels; z (depth, towards the camera negative) on the same scale.
    pub points: Vec<[f32; 3]>,
    /// The face flag, 0–1: how sure the model is that the view holds a face.
    pub presence: f32,
}

/// Five ratios of the mesh over the outer eye corners' distance, as the research measured them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ratios {
    /// The mouth corners' distance.
    pub mouth_width: f32,
    /// The inner lips' middles' distance.
    pub mouth_open: f32,
    /// Upper lid to mid brow, height, both sides' mean.
    pub brow: f32,
    /// Lid to lid, both eyes' mean.
    pub eye_open: f32,
    /// How far the mouth corners sit above the lips' middle (positive in a smile).
    pub corner_lift: f32,
}

impl Mesh {
    /// The point `i` (see [`point`]) in the image plane.
    pub fn xy(&self, i: usize) -> (f32, f32) {
        (self.points[i][0], self.points[i][1])
    }

    /// The five ratios. Heights are measured across the line of the outer eye corners, so a
    /// rolled head gives the ratios of the same face upright.
    pub fn ratios(&self) -> Ratios {
        use point::*;
        let dist = |a: usize, b: usize| {
            let ((ax, ay), (bx, by)) = (self.xy(a), self.xy(b));
            (ax - bx).hypot(ay - by)
        };
        let ((lx, ly), (rx, ry)) = (self.xy(EYE_OUTER_LEFT), self.xy(EYE_OUTER_RIGHT));
        let iod = dist(EYE_OUTER_LEFT, EYE_OUTER_RIGHT).max(1e-6);
        // "Down" in the face: the eyes' line turned a quarter, towards the mouth of an upright face.
        let (dx, dy) = (-(ry - ly) / iod, (rx - lx) / iod);
        let y = |i: usize| self.points[i][0] * dx + self.points[i][1] * dy;
        Ratios {
            mouth_width: dist(MOUTH_LEFT, MOUTH_RIGHT) / iod,
            mouth_open: dist(LIP_INNER_UPPER, LIP_INNER_LOWER) / iod,
            brow: ((y(LID_UPPER_LEFT) - y(BROW_LEFT)) + (y(LID_UPPER_RIGHT) - y(BROW_RIGHT))) / 2.0 / iod,
            eye_open: (dist(LID_UPPER_LEFT, LID_LOWER_LEFT) + dist(LID_UPPER_RIGHT, LID_LOWER_RIGHT)) / 2.0 / iod,
            corner_lift: ((y(LIP_INNER_UPPER) + y(LIP_INNER_LOWER)) - (y(MOUTH_LEFT) + y(MOUTH_RIGHT))) / 2.0 / iod,
        }
    }
}

/// The model, loaded, with its buffers.
pub struct FaceMesh {
    net: net::Net,
    scratch: net::Scratch,
    input: Vec<f32>,
}

impl FaceMesh {
    /// Loads the embedded model.
    pub fn new() -> Result<Self, String> {
        let weights = tflite::weights(MODEL).map_err(|e| format!("face mesh model: {e}"))?;
        let net = net::Net::from_weights(&weights).map_err(|e| format!("face mesh model: {e}"))?;
        Ok(Self { net, scratch: net::Scratch::default(), input: vec![0.0; INPUT * INPUT * 3] })
    }

    /// The network's raw outputs for an input (`INPUT² × 3`, HWC, RGB in [0, 1]).
    pub fn raw(&mut self, input: &[f32]) -> net::Raw {
        self.net.run(input, &mut self.scratch)
    }

    /// The mesh of the face in a square `view` of an RGB frame (black where the view leaves it);
    /// `None` for an empty frame or a view too small to hold a face.
    pub fn landmarks(&mut self, rgb: &[u8], w: usize, h: usize, view: Square) -> Option<Mesh> {
        if w == 0 || h == 0 || rgb.len() < w * h * 3 || view.side < 8.0 {
            return None;
        }
        sample_square(rgb, w, h, view, INPUT, (0.0, 1.0), &mut self.input);
        let raw = self.net.run(&self.input, &mut self.scratch);
        Some(Self::to_frame(&raw, view))
    }

    /// The mesh of the face in a square RGB crop (`side × side`, such as the model's input
    /// crop), scaled up to the mesh's input bilinearly, as the research did; points in the
    /// crop's pixels. `None` when `crop` is not `side² × 3` bytes.
    pub fn crop_landmarks(&mut self, crop: &[u8], side: usize) -> Option<Mesh> {
        if side == 0 {
            return None;
        }
        let img = image::ImageBuffer::<image::Rgb<u8>, &[u8]>::from_raw(side as u32, side as u32, crop)?;
        let big = image::imageops::resize(&img, INPUT as u32, INPUT as u32, image::imageops::FilterType::Triangle);
        self.input.iter_mut().zip(big.as_raw()).for_each(|(x, &v)| *x = v as f32 / 255.0);
        let raw = self.net.run(&self.input, &mut self.scratch);
        Some(Self::to_frame(&raw, Square { x: 0.0, y: 0.0, side: side as f32 }))
    }

    /// Raw outputs to a mesh in the frame's pixels, for a `view` of the frame.
    pub fn to_frame(raw: &net::Raw, view: Square) -> Mesh {
        let k = view.side / INPUT as f32;
        let points = raw.points.chunks_exact(3).map(|p| [view.x + p[0] * k, view.y + p[1] * k, p[2] * k]).collect();
        Mesh { points, presence: 1.0 / (1.0 + (-raw.face_logit.clamp(-80.0, 80.0)).exp()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Our forward pass against LiteRT's on the same input (`scripts/face_mesh_golden.py`).
    #[test]
    fn the_forward_pass_reproduces_litert() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let img = image::open(dir.join("face_mesh_input.png")).unwrap().to_rgb8();
        let input: Vec<f32> = img.as_raw().iter().map(|&v| v as f32 / 255.0).collect();
        let golden = facepilot_gestures::npy::NpyArray::read(&dir.join("face_mesh_golden.npy")).unwrap();
        assert_eq!(golden.shape, vec![POINTS * 3 + 1]);
        let mut m = FaceMesh::new().unwrap();
        let raw = m.raw(&input);
        let worst = raw.points.iter().zip(&golden.values).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 2e-3, "largest difference {worst} px"); // 1.1e-4 px here
        let flag = golden.values[POINTS * 3];
        assert!((raw.face_logit - flag).abs() < 2e-3, "face logit {} against {flag}", raw.face_logit);
        // A face, upright: eyes level and above the mouth, the mouth narrower than the eyes.
        let mesh = FaceMesh::to_frame(&raw, Square { x: 0.0, y: 0.0, side: INPUT as f32 });
        assert!(mesh.presence > 0.9, "{}", mesh.presence);
        let (l, r) = (mesh.xy(point::EYE_OUTER_LEFT), mesh.xy(point::EYE_OUTER_RIGHT));
        assert!(l.0 < r.0 && (l.1 - r.1).abs() < 0.1 * (r.0 - l.0), "{l:?} {r:?}");
        assert!(mesh.xy(point::LIP_INNER_UPPER).1 > l.1.max(r.1));
        let q = mesh.ratios();
        assert!((0.3..0.9).contains(&q.mouth_width), "{q:?}");
    }

    #[test]
    fn a_rolled_face_gives_the_ratios_of_the_upright_one() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let golden = facepilot_gestures::npy::NpyArray::read(&dir.join("face_mesh_golden.npy")).unwrap();
        let raw = net::Raw { points: golden.values[..POINTS * 3].to_vec(), face_logit: 0.0 };
        let upright = FaceMesh::to_frame(&raw, Square { x: 0.0, y: 0.0, side: INPUT as f32 });
        let (s, c) = 30f32.to_radians().sin_cos();
        let mut rolled = upright.clone();
        for p in &mut rolled.points {
            (p[0], p[1]) = (c * p[0] - s * p[1] + 50.0, s * p[0] + c * p[1] - 20.0);
        }
        let (a, b) = (upright.ratios(), rolled.ratios());
        for (x, y) in [(a.mouth_width, b.mouth_width), (a.brow, b.brow), (a.corner_lift, b.corner_lift)] {
            assert!((x - y).abs() < 1e-4, "{a:?} rolled {b:?}");
        }
        assert!(a.brow > 0.1, "the brows above the lids: {a:?}");
    }

    #[test]
    fn a_view_maps_back_to_the_frame() {
        let raw = net::Raw { points: vec![96.0; POINTS * 3], face_logit: 0.0 };
        let m = FaceMesh::to_frame(&raw, Square { x: 10.0, y: -20.0, side: 384.0 });
        assert_eq!(m.points[0], [10.0 + 192.0, -20.0 + 192.0, 192.0]);
        assert_eq!(m.presence, 0.5);
    }

    #[test]
    fn blank_or_tiny_views_give_no_mesh() {
        let mut m = FaceMesh::new().unwrap();
        assert!(m.landmarks(&[], 0, 0, Square { x: 0.0, y: 0.0, side: 100.0 }).is_none());
        assert!(m.landmarks(&[0; 300], 10, 10, Square { x: 0.0, y: 0.0, side: 4.0 }).is_none());
        let grey = vec![128u8; 64 * 64 * 3];
        let mesh = m.landmarks(&grey, 64, 64, Square { x: 0.0, y: 0.0, side: 64.0 }).unwrap();
        assert!(mesh.presence < 0.5, "a grey square is not a face: {}", mesh.presence);
    }
}
