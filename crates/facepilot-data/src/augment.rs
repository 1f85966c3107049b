//! Training augmentation: a random `Augment` per clip (photometric jitter, small
//! scale/shift/rotation, a flip half the time), applied by `facepilot-gestures`' warp; blobs of
//! colour behind the face (`backdrop`); a camera's colours, filter and noise (`camera_look`); a
//! face of other proportions (`reshape`).

use facepilot_gestures::Augment;

use crate::rng::Rng;

/// A random augmentation.
pub fn random(rng: &mut Rng) -> Augment {
    Augment {
        flip: rng.chance(0.5),
        brightness: rng.range(-0.25, 0.25),
        contrast: rng.range(0.8, 1.2),
        scale: rng.range(0.92, 1.08),
        shift: (rng.range(-0.05, 0.05), rng.range(-0.05, 0.05)),
        rotation: rng.range(-0.08, 0.08),
    }
}

/// A random augmentation of a clip labelled `label` (an index into `classes`) applied to its
/// `frames`; the label it then has. A flip swaps the label by name within `classes`, and is
/// left out when the mirrored class is not among them.
pub fn apply_random<S: AsRef<str>>(
    rng: &mut Rng,
    frames: &mut [f32],
    size: usize,
    classes: &[S],
    label: usize,
) -> usize {
    let mut a = random(rng);
    let label = match (a.flip, facepilot_gestures::mirrored(classes, label)) {
        (true, Some(m)) => m,
        (true, None) => {
            a.flip = false;
            label
        }
        (false, _) => label,
    };
    a.apply(frames, size);
    label
}

/// Pastes one to three blobs of flat colour (discs and rectangles) around the face, the same
/// place in every frame of a window of `frames` (`T × 3 × size × size`, normalised): things
/// behind the user that the room they enrolled in did not have. Most take the face's own
/// colour (the mean of the crop's centre) and lie beside the cheeks, since a skin-coloured
/// thing there is what a model fine-tuned in one room takes for a puffed cheek; the others a
/// random colour, anywhere around. Their centres lie 0.36–0.6 of the side from the crop's
/// centre, so they reach the face's outline at most, not its eyes or mouth.
pub fn backdrop(rng: &mut Rng, frames: &mut [f32], size: usize) {
    let plane = size * size;
    if size == 0 || frames.len() < 3 * plane {
        return;
    }
    let n = size as f32;
    let c = (n - 1.0) / 2.0;
    // The face's colour: the mean of the centre square (a fifth of the side) of the first frame.
    let half = (size / 10).max(1);
    let (lo, hi) = (size / 2 - half.min(size / 2), (size / 2 + half).min(size));
    let mut face = [0f32; 3];
    for (ch, f) in face.iter_mut().enumerate() {
        let p = &frames[ch * plane..(ch + 1) * plane];
        let mut sum = 0.0;
        for y in lo..hi {
            sum += p[y * size + lo..y * size + hi].iter().sum::<f32>();
        }
        *f = sum / ((hi - lo) * (hi - lo)) as f32;
    }
    let blobs = 1 + rng.below(3);
    for _ in 0..blobs {
        // Most beside the cheeks, whose outline a puff or a smile widens; the rest anywhere.
        let angle = if rng.chance(0.6) {
            rng.range(-0.5, 0.5) + if rng.chance(0.5) { std::f32::consts::PI } else { 0.0 }
        } else {
            rng.range(0.0, std::f32::consts::TAU)
        };
        let dist = rng.range(0.36, 0.6) * n;
        let (bx, by) = (c + dist * angle.cos(), c + dist * angle.sin());
        let r = rng.range(0.06, 0.16) * n;
        let (disc, aspect) = (rng.chance(0.5), rng.range(0.5, 2.0));
        let colour: [f32; 3] = if rng.chance(0.7) {
            let shade = rng.range(-0.15, 0.15);
            [face[0] + shade, face[1] + shade, face[2] + shade]
        } else {
            let v = [rng.unit(), rng.unit(), rng.unit()];
            std::array::from_fn(|ch| (v[ch] - facepilot_gestures::MEAN[ch]) / facepilot_gestures::STD[ch])
        };
        let (rx, ry) = (r * aspect.sqrt(), r / aspect.sqrt());
        let x0 = (bx - rx).floor().max(0.0) as usize;
        let x1 = ((bx + rx).ceil().max(0.0) as usize).min(size);
        let y0 = (by - ry).floor().max(0.0) as usize;
        let y1 = ((by + ry).ceil().max(0.0) as usize).min(size);
        for y in y0..y1 {
            for x in x0..x1 {
                let (u, v) = ((x as f32 - bx) / rx, (y as f32 - by) / ry);
                let inside = if disc { u * u + v * v <= 1.0 } else { u.abs() <= 1.0 && v.abs() <= 1.0 };
                if !inside {
                    continue;
                }
                for window_frame in frames.chunks_exact_mut(3 * plane) {
                    for (ch, &col) in colour.iter().enumerate() {
                        window_frame[ch * plane + y * size + x] = col;
                    }
                }
            }
        }
    }
}

/// Gives a window of `frames` (`T × 3 × size × size`, normalised) a camera's look, the same in
/// every frame but the noise: a saturation from washed out to vivid, a white-balance cast, a
/// gamma, a soft lens or a sharpening filter, sensor noise. Our renderer draws every face through
/// one ideal camera, and a real face's reading swings with each of these (a real smiling still
/// reads `smile` 0.04–0.71 under ffmpeg's saturation, sharpening and brightness filters), so a
/// model trained through many cameras has to read the face's shapes rather than its colours.
pub fn camera_look(rng: &mut Rng, frames: &mut [f32], size: usize) {
    let plane = size * size;
    if size == 0 || frames.len() < 3 * plane {
        return;
    }
    let saturation = rng.range(0.4, 1.7);
    let gain: [f32; 3] = std::array::from_fn(|_| rng.range(0.88, 1.12));
    let gamma = rng.range(0.7f32.ln(), 1.4f32.ln()).exp();
    // Negative: a blur of that strength; positive: an unsharp mask.
    let filter = match rng.below(3) {
        0 => -rng.range(0.3, 1.0),
        1 => rng.range(0.3, 1.5),
        _ => 0.0,
    };
    let noise = if rng.chance(0.6) { rng.range(0.0, 0.03) } else { 0.0 };
    let (mean, std) = (facepilot_gestures::MEAN, facepilot_gestures::STD);
    let mut soft = vec![0f32; plane];
    for frame in frames.chunks_exact_mut(3 * plane) {
        for i in 0..plane {
            let rgb: [f32; 3] = std::array::from_fn(|ch| (frame[ch * plane + i] * std[ch] + mean[ch]) * gain[ch]);
            let grey = facepilot_gestures::LUMA[0] * rgb[0]
                + facepilot_gestures::LUMA[1] * rgb[1]
                + facepilot_gestures::LUMA[2] * rgb[2];
            for (ch, v) in rgb.iter().enumerate() {
                frame[ch * plane + i] = (grey + saturation * (v - grey)).clamp(0.0, 1.0).powf(gamma);
            }
        }
        for p in frame.chunks_exact_mut(plane) {
            if filter != 0.0 {
                blur3(p, &mut soft, size);
                let a = filter.abs();
                for (v, &b) in p.iter_mut().zip(&soft) {
                    *v = if filter < 0.0 { *v + a * (b - *v) } else { *v + a * (*v - b) };
                }
            }
            if noise > 0.0 {
                for v in p.iter_mut() {
                    *v += noise * rng.normal();
                }
            }
        }
        for (ch, p) in frame.chunks_exact_mut(plane).enumerate() {
            for v in p.iter_mut() {
                *v = (v.clamp(0.0, 1.0) - mean[ch]) / std[ch];
            }
        }
    }
}

/// Brightens or darkens the luminance of a luma-and-mesh window (`T × 3 × size × size`,
/// normalised; channel 0 the luminance, 1 and 2 the face mesh's lines) by one gain for every
/// frame, 0.6–1.5× (log-uniform), the lines left as drawn. A network that reads the luminance
/// of our drawn faces alone reads a real face's crying behind a hand as rest at its own light
/// and as a smile a tenth brighter: its reading must rest on the lines and the shapes, not on
/// how bright the face is.
pub fn luma_gain(rng: &mut Rng, frames: &mut [f32], size: usize) {
    let plane = size * size;
    if size == 0 || frames.len() < 3 * plane {
        return;
    }
    let gain = rng.range(0.6f32.ln(), 1.5f32.ln()).exp();
    let (m, s) = (facepilot_gestures::MEAN[0], facepilot_gestures::STD[0]);
    for frame in frames.chunks_exact_mut(3 * plane) {
        for v in &mut frame[..plane] {
            *v = (((*v * s + m) * gain).clamp(0.0, 1.0) - m) / s;
        }
    }
}

/// Gives a window of `frames` (`T × 3 × size × size`, normalised) a face of other proportions,
/// the same in every frame: the width and the height stretched apart (0.88–1.12 each) about
/// the crop's centre, and the lower face moved up or down against the upper (up to 4 % of the
/// side, growing from nothing at the eyes' line to its full move at the chin). Our drawn faces
/// keep one layout of eyes, mouth and chin within narrow ranges, and a network trained on them
/// alone reads a real face's gesture by where its parts sit as well as by their shapes: a real
/// broad smile, read as rest, reads as a smile with its mouth 2 px lower or its face 5 %
/// narrower, and as a frown with its mouth 2 px higher.
pub fn reshape(rng: &mut Rng, frames: &mut [f32], size: usize) {
    let plane = size * size;
    if size == 0 || frames.len() < plane {
        return;
    }
    let (sx, sy) = (rng.range(0.88, 1.12), rng.range(0.88, 1.12));
    let drop = rng.range(-0.04, 0.04) * size as f32;
    let c = (size as f32 - 1.0) / 2.0;
    // The eyes' line sits about 0.12 of the side above the crop's centre (face::CENTRE_BELOW_EYES
    // and the framing of gen's frames), the chin about 0.4 below it.
    let (eyes, chin) = (c - 0.12 * size as f32, c + 0.4 * size as f32);
    let source: Vec<(usize, usize)> = (0..size)
        .flat_map(|y| (0..size).map(move |x| (x, y)))
        .map(|(x, y)| {
            let v = y as f32;
            let lower = ((v - eyes) / (chin - eyes)).clamp(0.0, 1.0);
            let (u, v) = ((x as f32 - c) / sx + c, (v - drop * lower - c) / sy + c);
            let at = |t: f32| t.round().clamp(0.0, c * 2.0) as usize;
            (at(u), at(v))
        })
        .collect();
    let mut src = vec![0f32; plane];
    for p in frames.chunks_exact_mut(plane) {
        src.copy_from_slice(p);
        for (v, &(x, y)) in p.iter_mut().zip(&source) {
            *v = src[y * size + x];
        }
    }
}

/// `out` = `p` (one `size × size` plane) blurred by the 3 × 3 binomial kernel, edges clamped.
fn blur3(p: &[f32], out: &mut [f32], size: usize) {
    let at = |x: isize, y: isize| {
        let c = |v: isize| v.clamp(0, size as isize - 1) as usize;
        p[c(y) * size + c(x)]
    };
    for y in 0..size as isize {
        for x in 0..size as isize {
            let mut sum = 0.0;
            for (dy, wy) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                for (dx, wx) in [(-1, 1.0), (0, 2.0), (1, 1.0)] {
                    sum += wy * wx * at(x + dx, y + dy);
                }
            }
            out[y as usize * size + x as usize] = sum / 16.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reshape_moves_the_face_the_same_in_every_frame_and_every_channel() {
        let (size, t) = (40, 2);
        let plane = size * size;
        // Each pixel holds its own position, so where it came from can be read back.
        let base: Vec<f32> = (0..t * 3 * plane).map(|i| (i % plane) as f32).collect();
        let mut moved_rows = 0;
        for seed in 0..16 {
            let mut frames = base.clone();
            reshape(&mut Rng::new(seed), &mut frames, size);
            let first = &frames[..plane];
            for p in frames.chunks_exact(plane) {
                assert_eq!(p, first, "seed {seed}: a frame or channel moved differently");
            }
            // The crop's centre stays near where it was: a stretch about it, a drop of 4 % at most.
            let centre = first[20 * size + 20] as usize;
            let (cx, cy) = (centre % size, centre / size);
            assert!(cx.abs_diff(20) <= 1 && cy.abs_diff(20) <= 3, "seed {seed}: the centre came from {cx},{cy}");
            moved_rows += usize::from(first != &base[..plane]);
        }
        assert!(moved_rows >= 15, "only {moved_rows} of 16 windows reshaped");
        let mut tiny = vec![1.0; 3];
        reshape(&mut Rng::new(1), &mut tiny, 0);
        assert_eq!(tiny, vec![1.0; 3]);
    }

    #[test]
    fn a_luma_gain_scales_the_luminance_alone_by_one_gain() {
        let (size, frames) = (6, 3);
        let plane = size * size;
        let (m, s) = (facepilot_gestures::MEAN[0], facepilot_gestures::STD[0]);
        let mut w: Vec<f32> = (0..frames * 3 * plane).map(|i| (((i % 17) + 1) as f32 / 40.0 - m) / s).collect();
        let before = w.clone();
        let mut gains = Vec::new();
        for seed in 0..8 {
            let mut x = before.clone();
            luma_gain(&mut Rng::new(seed), &mut x, size);
            // One gain for every pixel of channel 0 in every frame; the lines' channels untouched.
            let gain = |i: usize| (x[i] * s + m) / (before[i] * s + m);
            let g = gain(1);
            for f in 0..frames {
                let o = f * 3 * plane;
                for i in (o + 1)..(o + plane) {
                    assert!((gain(i) - g).abs() < 1e-3, "{} vs {g}", gain(i));
                }
                assert_eq!(x[o + plane..o + 3 * plane], before[o + plane..o + 3 * plane]);
            }
            assert!((0.6..=1.5).contains(&g), "{g}");
            gains.push(g);
        }
        assert!(gains.iter().any(|&g| g < 0.95) && gains.iter().any(|&g| g > 1.05), "{gains:?}");
        luma_gain(&mut Rng::new(1), &mut w[..5], size);
        assert_eq!(w, before, "a short window is left alone");
    }

    #[test]
    fn a_backdrop_paints_around_the_face_the_same_in_every_frame() {
        let (size, t) = (40, 3);
        let plane = size * size;
        let base: Vec<f32> = (0..t * 3 * plane).map(|i| ((i % 7) as f32) * 0.01 + 5.0).collect();
        let mut painted_any = false;
        for seed in 0..32 {
            let mut frames = base.clone();
            backdrop(&mut Rng::new(seed), &mut frames, size);
            let changed = |f: usize, ch: usize, y: usize, x: usize| {
                let i = f * 3 * plane + ch * plane + y * size + x;
                frames[i] != base[i]
            };
            for y in 0..size {
                for x in 0..size {
                    let (dx, dy) = (x as f32 - 19.5, y as f32 - 19.5);
                    // Centres at least 0.36 of the side out; a corner at most 0.16·√2.5 from its centre.
                    if (dx * dx + dy * dy).sqrt() < (0.36 - 0.16 * 2.5f32.sqrt()) * size as f32 - 1.0 {
                        assert!(!changed(0, 0, y, x), "seed {seed}: the face's centre painted at {x},{y}");
                    }
                    let first = changed(0, 0, y, x);
                    painted_any |= first;
                    for f in 1..t {
                        assert_eq!(changed(f, 0, y, x), first, "seed {seed}: frame {f} differs at {x},{y}");
                    }
                }
            }
        }
        assert!(painted_any, "no blob painted in 32 draws");
    }

    #[test]
    fn a_camera_look_keeps_a_window_in_range_and_its_frames_alike() {
        let (size, t) = (24, 2);
        let plane = size * size;
        let mean = facepilot_gestures::MEAN;
        let std = facepilot_gestures::STD;
        // A face-like window: the same gradient in both frames, a skin tone.
        let mut base = vec![0f32; t * 3 * plane];
        for f in 0..t {
            for ch in 0..3 {
                for i in 0..plane {
                    let v = [0.8, 0.6, 0.5][ch] * (0.5 + 0.5 * (i % size) as f32 / size as f32);
                    base[f * 3 * plane + ch * plane + i] = (v - mean[ch]) / std[ch];
                }
            }
        }
        let mut changed = 0;
        for seed in 0..16 {
            let mut frames = base.clone();
            camera_look(&mut Rng::new(seed), &mut frames, size);
            for (ch, p) in frames.chunks_exact(plane).enumerate() {
                let ch = ch % 3;
                for &v in p {
                    let raw = v * std[ch] + mean[ch];
                    assert!((-1e-5..=1.0 + 1e-5).contains(&raw), "seed {seed}: {raw} out of range");
                }
            }
            // Both frames had the same look: their channels' means differ by the noise alone.
            for ch in 0..3 {
                let mean_of =
                    |f: usize| frames[f * 3 * plane + ch * plane..][..plane].iter().sum::<f32>() / plane as f32;
                let diff = (mean_of(0) - mean_of(1)).abs();
                assert!(diff < 0.05, "seed {seed}: channel {ch}'s means differ by {diff}");
            }
            changed += (frames.iter().zip(&base).map(|(a, b)| (a - b).abs()).sum::<f32>() > 1.0) as usize;
        }
        assert!(changed >= 15, "only {changed} of 16 looks changed the window");
    }
}
