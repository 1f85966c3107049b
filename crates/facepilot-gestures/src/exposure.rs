//! The face crop's exposure, as a camera's automatic exposure would set it: a crop whose face is
//! darker than our drawn faces ever are (a dim room, a lamp behind, a webcam's low gain) is
//! brightened, one brighter than they are is darkened, and one within their range is left as it
//! is. A real face through a dim camera reads as rest (or as a wink, one eye in shadow) only
//! because no drawn face was that dark; the networks were never taught brightness.

use crate::LUMA;

/// The most a crop is brightened by, so that a black frame's noise is not stretched into a face.
pub const MAX_GAIN: f32 = 3.0;

/// The mean luma (0–1) of the crop's centre, the middle half of each side: the face's skin,
/// eyes and mouth, not the hair or the background around it. `None` for an empty crop.
pub fn centre_luma(rgb: &[u8], size: usize) -> Option<f32> {
    let (a, b) = (size / 4, size - size / 4);
    if b <= a || rgb.len() < 3 * size * size {
        return None;
    }
    let mut sum = 0.0f64;
    for y in a..b {
        for p in rgb[(y * size + a) * 3..(y * size + b) * 3].chunks_exact(3) {
            sum += (0..3).map(|c| LUMA[c] * p[c] as f32).sum::<f32>() as f64;
        }
    }
    Some((sum / ((b - a) * (b - a)) as f64 / 255.0) as f32)
}

/// The gain that brings a centre luma of `luma` into `[low, high]`: `low / luma` below it (at
/// most [`MAX_GAIN`]), `high / luma` above it, 1 within it.
pub fn exposure_gain(luma: f32, [low, high]: [f32; 2]) -> f32 {
    if luma < low {
        (low / luma.max(1e-6)).min(MAX_GAIN)
    } else if luma > high {
        high / luma
    } else {
        1.0
    }
}

/// Scales a `size × size` RGB crop in place so that its centre's mean luma lies in `range`
/// ([`exposure_gain`]); every channel by the same gain, so colours keep their balance. Returns
/// the gain.
pub fn expose(rgb: &mut [u8], size: usize, range: [f32; 2]) -> f32 {
    let Some(luma) = centre_luma(rgb, size) else { return 1.0 };
    let gain = exposure_gain(luma, range);
    if gain != 1.0 {
        for v in rgb.iter_mut() {
            *v = (*v as f32 * gain).round().min(255.0) as u8;
        }
    }
    gain
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A crop of one grey level with a darker frame around the centre (hair, background).
    fn crop(size: usize, centre: u8, around: u8) -> Vec<u8> {
        let (a, b) = (size / 4, size - size / 4);
        (0..size * size)
            .flat_map(|i| {
                let (x, y) = (i % size, i / size);
                let v = if (a..b).contains(&x) && (a..b).contains(&y) { centre } else { around };
                [v; 3]
            })
            .collect()
    }

    #[test]
    fn a_dark_face_is_brightened_to_the_range_and_a_bright_one_darkened() {
        let mut dark = crop(16, 80, 10);
        let gain = expose(&mut dark, 16, [0.7, 0.85]);
        assert!((gain - 0.7 * 255.0 / 80.0).abs() < 1e-3, "{gain}");
        assert!((centre_luma(&dark, 16).unwrap() - 0.7).abs() < 0.01);
        assert_eq!(dark[0], 22, "the frame around scales with it (10 × 2.23)");
        let mut bright = crop(16, 250, 250);
        expose(&mut bright, 16, [0.7, 0.85]);
        assert!((centre_luma(&bright, 16).unwrap() - 0.85).abs() < 0.01);
    }

    #[test]
    fn a_face_within_the_range_is_left_as_it_is() {
        let before = crop(16, 200, 30);
        let mut after = before.clone();
        assert_eq!(expose(&mut after, 16, [0.7, 0.85]), 1.0);
        assert_eq!(after, before);
    }

    #[test]
    fn the_gain_is_capped_and_saturates_without_wrapping() {
        let mut black = crop(16, 0, 0);
        assert_eq!(expose(&mut black, 16, [0.7, 0.85]), MAX_GAIN);
        assert!(black.iter().all(|&v| v == 0));
        // A bright frame around a dark centre: brightened, clipped at white.
        let mut halo = crop(16, 60, 240);
        expose(&mut halo, 16, [0.7, 0.85]);
        assert_eq!(halo[0], 255);
    }

    #[test]
    fn an_empty_or_short_crop_is_left_alone() {
        let mut none: Vec<u8> = Vec::new();
        assert_eq!(expose(&mut none, 0, [0.7, 0.85]), 1.0);
        let mut short = vec![5u8; 10];
        assert_eq!(expose(&mut short, 16, [0.7, 0.85]), 1.0);
        assert_eq!(centre_luma(&[], 0), None);
    }
}
