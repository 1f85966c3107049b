//! From RGB pixels to the network's input: a square crop resized to the model's side, then
//! ImageNet normalisation in CHW order. Training, evaluation and the live stream all go through
//! these two functions, so a model sees the same numbers everywhere.

/// Per-channel mean of the ImageNet normalisation (timm's GhostNet was trained with it).
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// Per-channel standard deviation of the ImageNet normalisation.
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Rec. 601 luma weights of R, G and B: a pixel's brightness, wherever one is measured.
pub const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// A square region of a frame, in pixels (may reach outside the frame: edges are clamped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Side.
    pub side: f32,
}

impl Square {
    /// The largest centred square of a `w`×`h` frame.
    pub fn centred(w: usize, h: usize) -> Self {
        let side = w.min(h) as f32;
        Self { x: (w as f32 - side) / 2.0, y: (h as f32 - side) / 2.0, side }
    }

    /// The smallest centred square holding a whole `w`×`h` frame (letterboxed).
    pub fn around(w: usize, h: usize) -> Self {
        let side = w.max(h) as f32;
        Self { x: (w as f32 - side) / 2.0, y: (h as f32 - side) / 2.0, side }
    }
}

/// Crops `region` out of an interleaved RGB `w`×`h` frame and resizes it to `size`×`size`
/// (bilinear taps, averaged over the output pixel's footprint when shrinking).
pub fn crop_resize(rgb: &[u8], w: usize, h: usize, region: Square, size: usize) -> Vec<u8> {
    let mut out = vec![0u8; size * size * 3];
    if w == 0 || h == 0 || rgb.len() < w * h * 3 || size == 0 {
        return out;
    }
    let scale = region.side / size as f32;
    // Taps per axis: enough that every source pixel under the footprint counts.
    let taps = (scale.ceil() as usize).clamp(1, 4);
    // Each tap's two neighbours and weight along an axis, worked out once per column and per
    // row rather than per sample (the same arithmetic, so the same bytes, several times faster).
    let axis = |origin: f32, len: usize| -> Vec<(usize, usize, f32)> {
        (0..size * taps)
            .map(|i| {
                let (o, t) = (i / taps, i % taps);
                let s =
                    (origin + (o as f32 + (t as f32 + 0.5) / taps as f32) * scale - 0.5).clamp(0.0, (len - 1) as f32);
                let a = s.floor() as usize;
                (a, (a + 1).min(len - 1), s - a as f32)
            })
            .collect()
    };
    let (cols, rows) = (axis(region.x, w), axis(region.y, h));
    let p = |x: usize, y: usize, c: usize| rgb[(y * w + x) * 3 + c] as f32;
    for oy in 0..size {
        for ox in 0..size {
            let mut acc = [0.0f32; 3];
            for &(y0, y1, fy) in &rows[oy * taps..(oy + 1) * taps] {
                for &(x0, x1, fx) in &cols[ox * taps..(ox + 1) * taps] {
                    for (c, a) in acc.iter_mut().enumerate() {
                        let top = p(x0, y0, c) * (1.0 - fx) + p(x1, y0, c) * fx;
                        let bottom = p(x0, y1, c) * (1.0 - fx) + p(x1, y1, c) * fx;
                        *a += top * (1.0 - fy) + bottom * fy;
                    }
                }
            }
            for (c, a) in acc.iter().enumerate() {
                out[(oy * size + ox) * 3 + c] = (a / (taps * taps) as f32).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// Writes a `size`×`size` interleaved RGB image into `out` (`3·size²` values) as normalised
/// CHW floats.
pub fn normalise_into(rgb: &[u8], size: usize, out: &mut [f32]) {
    let plane = size * size;
    for c in 0..3 {
        let (m, s) = (MEAN[c], STD[c]);
        let dst = &mut out[c * plane..(c + 1) * plane];
        for (i, d) in dst.iter_mut().enumerate() {
            *d = (rgb[i * 3 + c] as f32 / 255.0 - m) / s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_a_flat_colour_and_halves_a_gradient_cleanly() {
        let (w, h) = (40, 20);
        let flat: Vec<u8> = (0..w * h).flat_map(|_| [10u8, 120, 250]).collect();
        let out = crop_resize(&flat, w, h, Square::centred(w, h), 8);
        assert!(out.chunks(3).all(|p| p == [10, 120, 250]));
        // A left/right split stays split after shrinking.
        let split: Vec<u8> = (0..w * h).flat_map(|i| if i % w < w / 2 { [0u8; 3] } else { [200u8; 3] }).collect();
        let out = crop_resize(&split, w, h, Square { x: 0.0, y: 0.0, side: 20.0 }, 10);
        assert_eq!(out[0], 0);
        assert_eq!(out[9 * 3], 0);
        let out = crop_resize(&split, w, h, Square { x: 20.0, y: 0.0, side: 20.0 }, 10);
        assert_eq!(out[0], 200);
    }

    #[test]
    fn normalisation_is_channel_planar() {
        let rgb = [255u8, 0, 0, 255, 0, 0];
        let mut out = [0f32; 3 * 2];
        // A 1×1 image per call: the first pixel only.
        normalise_into(&rgb[..3], 1, &mut out[..3]);
        assert!((out[0] - (1.0 - MEAN[0]) / STD[0]).abs() < 1e-6);
        assert!((out[1] + MEAN[1] / STD[1]).abs() < 1e-6);
    }
}
