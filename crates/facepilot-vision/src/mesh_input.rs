//! The recognizer's input that drawn and real faces share (docs/research/face-mesh.md, step 2):
//! a face crop's luminance in the first channel, and the face mesh's lines drawn in the crop's
//! own frame in the other two: the lips (outer and inner edge, the mouth's opening filled at
//! half strength) in the second, the brows and the face's outline in the third.
//!
//! The mesh was trained on real faces and reads drawn ones as faces too, so these lines are the
//! same kind of thing on both; the pixels of a drawn face and of a real one are not. The lids
//! stay in the luminance (the mesh does not follow our drawn lids). A model's `config.json`
//! asks for this input with `"input": "luma_mesh"`; `facepilot mesh-input` turns a data folder
//! into it for training and evaluation, and [`crate::pipeline::Pipeline`] turns each live crop
//! into it, both through [`MeshInput::convert`].

use facepilot_gestures::LUMA;

use crate::face_mesh::{FaceMesh, Mesh};

/// Below this face flag the mesh is not drawn: its points would be noise.
pub const MIN_PRESENCE: f32 = 0.5;

/// MediaPipe's lip contours (`FACEMESH_LIPS`), as closed rings: outer edge, inner edge.
const LIPS_OUTER: [usize; 20] =
    [61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291, 375, 321, 405, 314, 17, 84, 181, 91, 146];
const LIPS_INNER: [usize; 20] =
    [78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87, 178, 88, 95];
/// The brows (`FACEMESH_*_EYEBROW`): upper and lower edge of each, open lines.
const BROWS: [[usize; 5]; 4] =
    [[70, 63, 105, 66, 107], [46, 53, 52, 65, 55], [300, 293, 334, 296, 336], [276, 283, 282, 295, 285]];
/// The face's outline (`FACEMESH_FACE_OVAL`), a closed ring.
const OVAL: [usize; 36] = [
    10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377, 152, 148, 176, 149, 150,
    136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109,
];

/// The name a model's config gives this input.
pub use facepilot_model::INPUT_LUMA_MESH as NAME;

/// The face mesh, ready to turn crops into the shared input.
pub struct MeshInput {
    mesh: FaceMesh,
    /// Soften the luminance outside the eyes with this blur radius (a model trained so).
    soften: Option<usize>,
}

impl MeshInput {
    /// Loads the embedded face mesh.
    pub fn new() -> Result<Self, String> {
        Ok(Self { mesh: FaceMesh::new()?, soften: None })
    }

    /// The same, every converted crop's luminance then softened outside the eyes with this blur
    /// radius (a model's `soften_luma`), as `mesh-input --soften-luma 1 --soften-keep-eyes`
    /// softens its training data.
    pub fn softened(radius: usize) -> Result<Self, String> {
        Ok(Self { mesh: FaceMesh::new()?, soften: Some(radius) })
    }

    /// A `side × side` RGB crop as the shared input (the same size, interleaved bytes); its
    /// lines left blank where the mesh finds no face.
    pub fn convert(&mut self, crop: &[u8], side: usize) -> Vec<u8> {
        let (mut out, mesh) = self.convert_with_mesh(crop, side);
        if let Some(radius) = self.soften {
            soften_luma(&mut out, side, radius, mesh.as_ref().and_then(eye_box));
        }
        out
    }

    /// The same, never softened, and the mesh it drew (`None` where it found no face).
    pub fn convert_with_mesh(&mut self, crop: &[u8], side: usize) -> (Vec<u8>, Option<Mesh>) {
        let mesh = self.mesh.crop_landmarks(crop, side).filter(|m| m.presence >= MIN_PRESENCE);
        (draw(crop, side, mesh.as_ref()), mesh)
    }
}

/// Converts every frame (`side × side` RGB) in place as the live path converts a crop for a
/// model with this `soften_luma` ([`MeshInput::convert`]): `eval` reads a data folder so for a
/// model's luma-and-mesh partner. Runs on `threads` threads, a face mesh each.
pub fn convert_all(
    frames: &mut [&mut Vec<u8>],
    side: usize,
    soften: Option<usize>,
    threads: usize,
) -> Result<(), String> {
    let per = frames.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let workers: Vec<_> = frames
            .chunks_mut(per)
            .map(|chunk| {
                s.spawn(move || -> Result<(), String> {
                    let mut mesh = match soften {
                        Some(radius) => MeshInput::softened(radius)?,
                        None => MeshInput::new()?,
                    };
                    for frame in chunk.iter_mut() {
                        **frame = mesh.convert(frame, side);
                    }
                    Ok(())
                })
            })
            .collect();
        workers.into_iter().try_for_each(|w| w.join().unwrap_or_else(|_| Err("a face mesh worker panicked".into())))
    })
}

/// The box around both eyes, lids and corners (`[x0, y0, x1, y1]`, crop pixels) that
/// `soften_luma` can leave sharp: the lids are read from the luminance only (the mesh does not
/// follow our drawn lids), so softening them would make a blink look like a resting face. It
/// reaches a tenth of the eye distance past the corners and lids, short of the brows (about
/// 0.22 of it above the lids).
pub fn eye_box(mesh: &Mesh) -> Option<[f32; 4]> {
    use crate::face_mesh::point::*;
    let at = |i: usize| mesh.points.get(i).map(|p| (p[0], p[1]));
    let (l, r) = (at(EYE_OUTER_LEFT)?, at(EYE_OUTER_RIGHT)?);
    let d = ((r.0 - l.0).powi(2) + (r.1 - l.1).powi(2)).sqrt();
    let pts = [l, r, at(LID_UPPER_LEFT)?, at(LID_LOWER_LEFT)?, at(LID_UPPER_RIGHT)?, at(LID_LOWER_RIGHT)?];
    if !d.is_finite() || d < 1.0 || pts.iter().any(|p| !p.0.is_finite() || !p.1.is_finite()) {
        return None;
    }
    let m = 0.1 * d;
    let fold = |f: fn(f32, f32) -> f32, init: f32, x: bool| pts.iter().map(|p| if x { p.0 } else { p.1 }).fold(init, f);
    Some([
        fold(f32::min, f32::INFINITY, true) - m,
        fold(f32::min, f32::INFINITY, false) - m,
        fold(f32::max, f32::NEG_INFINITY, true) + m,
        fold(f32::max, f32::NEG_INFINITY, false) + m,
    ])
}

/// The shared input from a crop and its mesh (points in the crop's pixels), `None` for none.
pub fn draw(crop: &[u8], side: usize, mesh: Option<&Mesh>) -> Vec<u8> {
    let n = side * side;
    let mut out = vec![0u8; n * 3];
    if crop.len() < n * 3 {
        return out;
    }
    let mut lips = vec![0f32; n];
    let mut rest = vec![0f32; n];
    if let Some(m) = mesh.filter(|m| m.points.len() > 467) {
        let at = |i: usize| (m.points[i][0], m.points[i][1]);
        let inner: Vec<(f32, f32)> = LIPS_INNER.iter().map(|&i| at(i)).collect();
        fill(&mut lips, side, &inner, 0.5);
        ring(&mut lips, side, &LIPS_OUTER.map(at), true);
        ring(&mut lips, side, &inner, true);
        for brow in &BROWS {
            ring(&mut rest, side, &brow.map(at), false);
        }
        ring(&mut rest, side, &OVAL.map(at), true);
    }
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        let p = &crop[i * 3..i * 3 + 3];
        let y = LUMA[0] * p[0] as f32 + LUMA[1] * p[1] as f32 + LUMA[2] * p[2] as f32;
        px[0] = y.round().clamp(0.0, 255.0) as u8;
        px[1] = (lips[i] * 255.0).round() as u8;
        px[2] = (rest[i] * 255.0).round() as u8;
    }
    out
}

/// Blurs the luminance of a converted input in place (a box of `radius` px, twice: about a
/// Gaussian of `0.8·radius` px) and halves its contrast about its mean, the lines kept: a
/// training augmentation (`mesh-input --soften-luma`) that takes from the luminance the fine
/// shading and texture in which drawn and real faces differ, so the network learns to read the
/// mouth and brows from the lines. Inside `keep` (an [`eye_box`]) the luminance is left as it
/// was, blending into the softened one over 2 px at its edge.
pub fn soften_luma(input: &mut [u8], side: usize, radius: usize, keep: Option<[f32; 4]>) {
    let n = side * side;
    if input.len() < n * 3 || side == 0 {
        return;
    }
    let mut y: Vec<f32> = input.chunks_exact(3).take(n).map(|p| p[0] as f32).collect();
    for _ in 0..2 {
        y = box_blur(&box_blur(&y, side, radius, true), side, radius, false);
    }
    let mean = y.iter().sum::<f32>() / n as f32;
    for (i, (px, v)) in input.chunks_exact_mut(3).zip(&y).enumerate() {
        let soft = mean + 0.5 * (v - mean);
        // How far inside the kept box the pixel's centre lies, in px: 2 or more keeps it all.
        let inside = keep.map_or(0.0, |[x0, y0, x1, y1]| {
            let (x, yy) = ((i % side) as f32 + 0.5, (i / side) as f32 + 0.5);
            ((x - x0).min(x1 - x).min(yy - y0).min(y1 - yy) / 2.0).clamp(0.0, 1.0)
        });
        px[0] = (inside * px[0] as f32 + (1.0 - inside) * soft).round().clamp(0.0, 255.0) as u8;
    }
}

/// One pass of a box blur along rows (`along_rows`) or columns, the edges clamped.
fn box_blur(plane: &[f32], side: usize, radius: usize, along_rows: bool) -> Vec<f32> {
    let at = |line: usize, k: usize| if along_rows { line * side + k } else { k * side + line };
    let mut out = vec![0f32; plane.len()];
    let width = (2 * radius + 1) as f32;
    for line in 0..side {
        for k in 0..side {
            let sum: f32 =
                (0..=2 * radius).map(|d| plane[at(line, (k + d).saturating_sub(radius).min(side - 1))]).sum();
            out[at(line, k)] = sum / width;
        }
    }
    out
}

/// Draws the polyline through `points` (closed back to its first point if `closed`), a pixel
/// wide and anti-aliased, into `plane` (values 0–1, the brighter kept where lines cross).
fn ring(plane: &mut [f32], side: usize, points: &[(f32, f32)], closed: bool) {
    let k = points.len();
    let segments = if closed { k } else { k.saturating_sub(1) };
    for s in 0..segments {
        segment(plane, side, points[s], points[(s + 1) % k]);
    }
}

/// One anti-aliased segment: full strength within half a pixel of it, fading out over the next.
fn segment(plane: &mut [f32], side: usize, a: (f32, f32), b: (f32, f32)) {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = (dx * dx + dy * dy).max(1e-9);
    let lo = |u: f32, v: f32| (u.min(v) - 1.5).floor().max(0.0) as usize;
    let hi = |u: f32, v: f32| ((u.max(v) + 1.5).ceil().max(0.0) as usize).min(side);
    for y in lo(a.1, b.1)..hi(a.1, b.1) {
        for x in lo(a.0, b.0)..hi(a.0, b.0) {
            // Pixel centres at +0.5, as the mesh's coordinates count them.
            let (px, py) = (x as f32 + 0.5 - a.0, y as f32 + 0.5 - a.1);
            let t = ((px * dx + py * dy) / len2).clamp(0.0, 1.0);
            let d = (px - t * dx).hypot(py - t * dy);
            let v = (1.5 - d).clamp(0.0, 1.0);
            let cell = &mut plane[y * side + x];
            *cell = cell.max(v);
        }
    }
}

/// Fills the polygon through `points` at `value` (pixel centres inside it, even-odd rule).
fn fill(plane: &mut [f32], side: usize, points: &[(f32, f32)], value: f32) {
    let k = points.len();
    if k < 3 || points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
        return;
    }
    for y in 0..side {
        let cy = y as f32 + 0.5;
        let mut xs: Vec<f32> = Vec::new();
        for i in 0..k {
            let (a, b) = (points[i], points[(i + 1) % k]);
            if (a.1 <= cy) != (b.1 <= cy) {
                xs.push(a.0 + (cy - a.1) / (b.1 - a.1) * (b.0 - a.0));
            }
        }
        xs.sort_by(f32::total_cmp);
        for pair in xs.chunks_exact(2) {
            let x0 = (pair[0] - 0.5).ceil().max(0.0) as usize;
            let x1 = ((pair[1] - 0.5).floor() + 1.0).clamp(0.0, side as f32) as usize;
            for x in x0..x1 {
                let cell = &mut plane[y * side + x];
                *cell = cell.max(value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mesh_with(points: impl Fn(usize) -> (f32, f32)) -> Mesh {
        Mesh { points: (0..468).map(points).map(|(x, y)| [x, y, 0.0]).collect(), presence: 1.0 }
    }

    #[test]
    fn the_luminance_goes_first_and_no_mesh_leaves_the_lines_blank() {
        let crop: Vec<u8> = (0..16 * 16).flat_map(|_| [200u8, 100, 50]).collect();
        let out = draw(&crop, 16, None);
        let y = (0.299f32 * 200.0 + 0.587 * 100.0 + 0.114 * 50.0).round() as u8;
        assert!(out.chunks(3).all(|p| p == [y, 0, 0]), "{:?}", &out[..3]);
        // A crop of the wrong size: a blank input, not a panic.
        assert!(draw(&crop[..10], 16, None).iter().all(|&v| v == 0));
    }

    #[test]
    fn an_open_mouth_is_filled_and_its_edges_drawn() {
        // Every point at pixel (20, 20)'s centre but the inner lips, a 10 × 6 ring about it.
        let mesh = mesh_with(|i| match LIPS_INNER.iter().position(|&p| p == i) {
            Some(k) => {
                let a = k as f32 / LIPS_INNER.len() as f32 * std::f32::consts::TAU;
                (20.5 + 5.0 * a.cos(), 20.5 + 3.0 * a.sin())
            }
            None => (20.5, 20.5),
        });
        let out = draw(&vec![0u8; 40 * 40 * 3], 40, Some(&mesh));
        let lips = |x: usize, y: usize| out[(y * 40 + x) * 3 + 1];
        let rest = |x: usize, y: usize| out[(y * 40 + x) * 3 + 2];
        assert_eq!(lips(25, 20), 255, "the ring's right edge");
        assert_eq!(lips(22, 20), 128, "inside the mouth, half strength");
        assert_eq!(lips(30, 20), 0, "outside it");
        assert_eq!(rest(30, 20), 0);
        assert_eq!(rest(20, 20), 255, "brows and outline collapsed onto the centre");
    }

    #[test]
    fn softening_blurs_and_flattens_the_luminance_and_keeps_the_lines() {
        let side = 16;
        let mut crop = vec![0u8; side * side * 3];
        for y in 0..side {
            for x in 8..side {
                crop[(y * side + x) * 3..][..3].copy_from_slice(&[200, 200, 200]);
            }
        }
        let mut input = draw(&crop, side, None);
        input[1] = 255;
        input[(5 * side + 3) * 3 + 2] = 128;
        let sharp = input.clone();
        let mut kept = input.clone();
        soften_luma(&mut input, side, 2, None);
        let luma = |x: usize| input[(8 * side + x) * 3];
        // The step is spread over the blur's width, and its range halved about the mean (100).
        assert!(luma(0) >= 49 && luma(0) <= 51, "{}", luma(0));
        assert!(luma(15) >= 149 && luma(15) <= 151, "{}", luma(15));
        assert!(luma(7) > luma(4) && luma(7) < luma(11), "{} {} {}", luma(4), luma(7), luma(11));
        assert_eq!((input[1], input[(5 * side + 3) * 3 + 2]), (255, 128));
        // An eye box keeps its inside sharp and softens the rest as before.
        soften_luma(&mut kept, side, 2, Some([3.0, 1.0, 13.0, 8.0]));
        let at = |v: &[u8], x: usize, y: usize| v[(y * side + x) * 3];
        assert_eq!((at(&kept, 7, 4), at(&kept, 8, 4)), (at(&sharp, 7, 4), at(&sharp, 8, 4)), "inside: as it was");
        assert_eq!(at(&kept, 7, 10), at(&input, 7, 10), "outside: softened");
        assert_eq!(at(&kept, 0, 4), at(&input, 0, 4));
    }

    #[test]
    fn the_eye_box_spans_both_eyes_and_stops_short_of_the_brows() {
        use crate::face_mesh::point::*;
        let m = mesh_with(|i| match i {
            EYE_OUTER_LEFT => (20.0, 30.0),
            EYE_OUTER_RIGHT => (60.0, 30.0),
            LID_UPPER_LEFT | LID_UPPER_RIGHT => (30.0, 27.0),
            LID_LOWER_LEFT | LID_LOWER_RIGHT => (30.0, 33.0),
            _ => (40.0, 40.0),
        });
        let [x0, y0, x1, y1] = eye_box(&m).unwrap();
        assert_eq!((x0, x1), (16.0, 64.0));
        assert_eq!((y0, y1), (23.0, 37.0));
        assert!(y0 > 27.0 - 0.22 * 40.0, "the brows stay outside");
        assert!(eye_box(&mesh_with(|_| (5.0, 5.0))).is_none(), "collapsed eyes give no box");
    }

    #[test]
    fn points_off_the_crop_or_not_numbers_are_skipped() {
        let far = mesh_with(|i| (-500.0 - i as f32, 900.0));
        let out = draw(&[9u8; 8 * 8 * 3], 8, Some(&far));
        assert!(out.chunks(3).all(|p| p[1] == 0 && p[2] == 0));
        let nan = mesh_with(|_| (f32::NAN, 1.0));
        let out = draw(&[9u8; 8 * 8 * 3], 8, Some(&nan));
        assert!(out.chunks(3).all(|p| p[1] == 0 && p[2] == 0));
    }
}
