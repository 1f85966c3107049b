//! The face front end: BlazeFace and the alignment on real stills (upright and rolled ±30°),
//! a face cut by the frame's edge, the tracked face among several, no box on faceless frames,
//! and the face-lost `STOP` on a cut.

use std::path::{Path, PathBuf};

use facepilot_data::actor::{Actor, Script};
use facepilot_gestures::Square;
use facepilot_model::{Gba, GbaConfig};
use facepilot_protocol::bindings::Profile;
use facepilot_vision::blazeface::{BlazeFace, Detection};
use facepilot_vision::face::{FaceBox, FaceFinder};
use facepilot_vision::source::Frame;
use facepilot_vision::{Event, FaceMode, Pipeline};

fn shared(name: &str) -> PathBuf {
    let base = std::env::var_os("FACEPILOT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    base.join("realface").join(name)
}

fn still(name: &str) -> (Vec<u8>, usize, usize) {
    let img = image::open(shared(name)).unwrap_or_else(|e| panic!("{name}: {e}")).to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    (img.into_raw(), w, h)
}

/// `rgb` turned by `deg` about its centre (bilinear; black outside).
fn rotated(rgb: &[u8], w: usize, h: usize, deg: f32) -> Vec<u8> {
    let (s, c) = deg.to_radians().sin_cos();
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let mut out = vec![0u8; rgb.len()];
    for y in 0..h {
        for x in 0..w {
            // Inverse map: where this output pixel comes from.
            let (dx, dy) = (x as f32 - cx, y as f32 - cy);
            let (sx, sy) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
            if sx < 0.0 || sy < 0.0 || sx >= (w - 1) as f32 || sy >= (h - 1) as f32 {
                continue;
            }
            let (x0, y0) = (sx as usize, sy as usize);
            let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
            for ch in 0..3 {
                let p = |xx: usize, yy: usize| rgb[(yy * w + xx) * 3 + ch] as f32;
                let v = p(x0, y0) * (1.0 - fx) * (1.0 - fy)
                    + p(x0 + 1, y0) * fx * (1.0 - fy)
                    + p(x0, y0 + 1) * (1.0 - fx) * fy
                    + p(x0 + 1, y0 + 1) * fx * fy;
                out[(y * w + x) * 3 + ch] = v.round() as u8;
            }
        }
    }
    out
}

fn best(d: &mut BlazeFace, rgb: &[u8], w: usize, h: usize) -> Option<Detection> {
    d.detect(rgb, w, h, Square::around(w, h)).into_iter().next()
}

type Point = (f32, f32);

/// Eyes (image left, image right) set by hand on each still, px.
const EYES: [(&str, Point, Point); 5] = [
    ("posed_surprise.jpg", (197.0, 240.0), (330.0, 243.0)),
    ("posed_happy.jpg", (190.0, 256.0), (320.0, 260.0)),
    ("posed_angry.jpg", (160.0, 266.0), (290.0, 264.0)),
    ("posed_disgust.jpg", (97.0, 270.0), (182.0, 276.0)),
    ("man_smiling.jpg", (230.0, 250.0), (313.0, 242.0)),
];

#[test]
#[ignore = "needs ../shared"]
fn shared_blazeface_finds_the_eyes_on_real_stills_upright_rolled_and_in_poor_light() {
    let mut d = BlazeFace::new().unwrap();
    for (name, l, r) in EYES {
        let (rgb, w, h) = still(name);
        let f = best(&mut d, &rgb, w, h).unwrap_or_else(|| panic!("{name}: no face"));
        let tol = 0.12 * (r.0 - l.0);
        let ((lx, ly), (rx, ry)) = f.eyes();
        for (got, want) in [((lx, ly), l), ((rx, ry), r)] {
            let err = ((got.0 - want.0).powi(2) + (got.1 - want.1).powi(2)).sqrt();
            assert!(err < tol, "{name}: eye at {got:?}, set at {want:?}");
        }
        // The box holds both eyes and the mouth.
        let b = f.face;
        for (x, y) in [(lx, ly), (rx, ry), f.keypoints[3]] {
            assert!(x > b.x && x < b.x + b.w && y > b.y && y < b.y + b.h, "{name}: {b:?}");
        }
        // Dim light, and light from one side only.
        let dim: Vec<u8> = rgb.iter().map(|&v| (v as f32 * 0.3) as u8).collect();
        let uneven: Vec<u8> = rgb
            .iter()
            .enumerate()
            .map(|(i, &v)| (v as f32 * (0.15 + 0.85 * ((i / 3) % w) as f32 / w as f32)) as u8)
            .collect();
        for (light, img) in [("dim", dim), ("uneven", uneven)] {
            let g = best(&mut d, &img, w, h).unwrap_or_else(|| panic!("{name} in {light} light: no face"));
            let ((gx, gy), _) = g.eyes();
            assert!(((gx - l.0).powi(2) + (gy - l.1).powi(2)).sqrt() < 2.0 * tol, "{name} in {light} light: {g:?}");
        }
        for deg in [-30.0f32, 30.0] {
            let turned = rotated(&rgb, w, h, deg);
            let g = best(&mut d, &turned, w, h).unwrap_or_else(|| panic!("{name} rolled {deg}°: no face"));
            let upright = (r.1 - l.1).atan2(r.0 - l.0).to_degrees();
            let roll = g.roll().to_degrees();
            assert!((roll - upright - deg).abs() < 8.0, "{name} rolled {deg}°: eyes say {roll:.1}°");
        }
    }
}

#[test]
#[ignore = "needs ../shared"]
fn shared_the_tracked_face_keeps_control_among_several() {
    let (rgb, w, h) = still("group_smiling.jpg");
    let mut f = FaceFinder::new(300).unwrap();
    let same = |a: &FaceBox, b: &FaceBox| {
        let ((ax, ay), (bx, by)) = (a.centre(), b.centre());
        ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt() < 0.3 * a.w.min(b.w)
    };
    // The whole frame finds a face; its next looks (around it) size it better.
    f.find(&rgb, w, h, 0).expect("a face in the group");
    let first = f.find(&rgb, w, h, 33_333).expect("still there").detection.face;
    // The same view for a second: the same face all along.
    for i in 2..30u64 {
        let got = f.find(&rgb, w, h, i * 33_333).expect("still there").detection.face;
        assert!(same(&got, &first), "frame {i}: {got:?} vs {first:?}");
    }
    // Its face covered: no face for it (no box is kept), and another takes over only after 300 ms.
    let mut covered = rgb.clone();
    let pad = 0.2 * first.w;
    for y in (first.y - pad).max(0.0) as usize..((first.y + first.h + pad) as usize).min(h) {
        for x in (first.x - pad).max(0.0) as usize..((first.x + first.w + pad) as usize).min(w) {
            covered[(y * w + x) * 3..][..3].fill(0);
        }
    }
    let t0 = 30 * 33_333;
    let mut taken_at = None;
    for i in 0..20u64 {
        let t = t0 + i * 33_333;
        if let Some(g) = f.find(&covered, w, h, t) {
            assert!(!same(&g.detection.face, &first), "the covered face is not found");
            taken_at.get_or_insert(t);
        }
    }
    let taken_at = taken_at.expect("another face takes over");
    assert!(taken_at - (t0 - 33_333) > 300_000, "not before the tracked face counts as lost");
}

/// `rgb` moved `dx` px to the left, grey where the picture has left.
fn shifted_left(rgb: &[u8], w: usize, h: usize, dx: usize) -> Vec<u8> {
    let mut out = vec![90u8; rgb.len()];
    for y in 0..h {
        let row = &rgb[y * w * 3..(y + 1) * w * 3];
        out[y * w * 3..][..(w - dx) * 3].copy_from_slice(&row[dx * 3..]);
    }
    out
}

#[test]
#[ignore = "needs ../shared"]
fn shared_a_face_coming_in_at_the_frames_edge_starts_a_track_after_a_closer_look() {
    // The surprised face with 42 % of its picture out of view at the left, as a person walking
    // in shows it: the whole frame's view is unsure of it (under the score a track starts at).
    let (rgb, w, h) = still("posed_surprise.jpg");
    let cut = shifted_left(&rgb, w, h, w * 42 / 100);
    let mut d = BlazeFace::new().unwrap();
    let whole = best(&mut d, &cut, w, h).expect("the whole frame's view sees something");
    assert!(
        whole.face.score < facepilot_vision::face::START_SCORE,
        "the whole view alone would start a track ({}): the test no longer tests the closer look",
        whole.face.score
    );
    let mut f = FaceFinder::new(300).unwrap();
    let found = f.find(&cut, w, h, 0).expect("the closer look finds the face");
    assert_eq!(f.views, 2);
    assert!(found.detection.face.iou(&whole.face) > 0.5, "{:?} vs {:?}", found.detection.face, whole.face);
    // The eye still in view is where the still's hand-set eye went (the other is out of view).
    let (_, (rx, ry)) = found.detection.eyes();
    let (l, r) = (EYES[0].1, EYES[0].2);
    let dx = (w * 42 / 100) as f32;
    let tol = 0.15 * (r.0 - l.0);
    assert!(((rx - (r.0 - dx)).powi(2) + (ry - r.1).powi(2)).sqrt() < tol, "the eye in view at {rx},{ry}");
}

fn pipeline() -> Pipeline {
    let config = GbaConfig::new().with_width(0.25).with_image_size(32).with_frames(4).with_hidden(8);
    let net = Gba::new(&config, &facepilot_model::infer::cpu()).unwrap();
    Pipeline::new(config, &net, &Profile::default(), FaceMode::Detector).unwrap()
}

#[test]
fn a_cut_to_black_loses_the_face_at_once_and_stops_within_300_ms() {
    let actor = Actor::new(90_003, 1, &Script::parse("5 smile").unwrap());
    let mut p = pipeline();
    let (mut lost_at, mut first_black) = (None, None);
    for i in 0..60u64 {
        let t = i * 33_333;
        let rgb = if i < 30 { actor.frame(i, 160).0 } else { vec![0u8; 160 * 160 * 3] };
        let f = Frame { rgb, width: 160, height: 160, index: i, captured_at_us: t, truth: None };
        let mut out = p.process(&f);
        p.frame_done(&f, &mut out);
        if i < 30 {
            assert!(out.face.is_some(), "frame {i}: the actor's face");
        } else {
            first_black.get_or_insert(t);
            assert!(out.face.is_none(), "frame {i}: a box on a black frame");
            assert!(out.detection.is_none());
        }
        if out.events.iter().any(|e| matches!(e, Event::FaceLost { .. })) {
            lost_at.get_or_insert(t);
        }
    }
    let delay = lost_at.expect("a face-lost STOP") - first_black.unwrap();
    assert!(delay <= 300_000, "STOP {delay} µs after the first faceless frame");
    assert!(delay >= 266_000, "not before the rule's 300 ms: {delay} µs");
}

#[test]
fn no_face_is_found_in_frames_without_one() {
    let mut d = BlazeFace::new().unwrap();
    let (w, h) = (320, 240);
    let flat = vec![128u8; w * h * 3];
    let ramp: Vec<u8> = (0..w * h * 3).map(|i| ((i / 3) % w * 255 / w) as u8).collect();
    let noise: Vec<u8> = (0..w * h * 3).map(|i| (i as u32).wrapping_mul(2_654_435_761).rotate_left(7) as u8).collect();
    for (name, rgb) in [("flat", flat), ("ramp", ramp), ("noise", noise)] {
        assert!(best(&mut d, &rgb, w, h).is_none(), "a face in the {name} frame");
    }
}

#[test]
fn the_synthetic_actor_is_found_in_every_frame_and_cropped_like_its_training_frames() {
    let actor = Actor::new(90_004, 2, &Script::random(6.0, 4));
    let mut f = FaceFinder::new(300).unwrap();
    for i in 0..180u64 {
        let (rgb, truth) = actor.frame(i, 160);
        let got = f.find(&rgb, 160, 160, i * 33_333).unwrap_or_else(|| panic!("frame {i}: no face"));
        let (cx, cy, side) = truth.face;
        let c = got.crop;
        let off = ((c.x + c.side / 2.0 - cx).powi(2) + (c.y + c.side / 2.0 - cy).powi(2)).sqrt() / side;
        assert!(off < 0.1 && (c.side / side - 1.0).abs() < 0.15, "frame {i}: crop {c:?} vs {:?}", truth.face);
    }
}

/// The face mesh on the crop the recognizer sees of each real still: a face, its outer eye
/// corners by the eyes set by hand, and the ratios that read the posed gestures as the research
/// found them (docs/research/face-mesh.md): the two smiles the widest mouths with their corners
/// lifted, the surprise a mouth as narrow as a resting one and open.
#[test]
#[ignore = "needs ../shared"]
fn shared_the_face_mesh_reads_real_stills() {
    use facepilot_vision::face_mesh::{FaceMesh, point};
    let mut mesh = FaceMesh::new().unwrap();
    let mut ratios = std::collections::HashMap::new();
    for (name, l, r) in EYES {
        let (rgb, w, h) = still(name);
        let mut f = FaceFinder::new(300).unwrap();
        let crop = (0..5u64).filter_map(|i| f.find(&rgb, w, h, i * 33_333)).last().expect("a face").crop;
        let m = mesh.landmarks(&rgb, w, h, crop).unwrap();
        assert!(m.presence > 0.9, "{name}: face flag {}", m.presence);
        // The outer corners lie outside the eyes set by hand, on their line, within half the
        // eyes' distance (the disgust still's turned head puts its far corner that far out).
        let iod = r.0 - l.0;
        for (got, want, out) in [(m.xy(point::EYE_OUTER_LEFT), l, -1.0), (m.xy(point::EYE_OUTER_RIGHT), r, 1.0)] {
            let beyond = (got.0 - want.0) * out;
            assert!(
                beyond > 0.0 && beyond < 0.5 * iod && (got.1 - want.1).abs() < 0.15 * iod,
                "{name}: eye corner at {got:?}, eye set at {want:?}"
            );
        }
        ratios.insert(name, m.ratios());
    }
    let q = |n: &str| ratios[n];
    for smile in ["posed_happy.jpg", "man_smiling.jpg"] {
        for other in ["posed_surprise.jpg", "posed_angry.jpg", "posed_disgust.jpg"] {
            assert!(q(smile).mouth_width > q(other).mouth_width + 0.05, "{smile} against {other}");
        }
        assert!(q(smile).corner_lift > 0.03, "{smile}: corners not lifted");
    }
    // The surprise opens the mouth as wide as the toothy smile does, and the closed mouths far less.
    for closed in ["man_smiling.jpg", "posed_angry.jpg", "posed_disgust.jpg"] {
        assert!(q("posed_surprise.jpg").mouth_open > 1.8 * q(closed).mouth_open, "surprise against {closed}");
    }
}
