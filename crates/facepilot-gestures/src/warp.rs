//! One change applied the same way to every frame of a clip: photometric (brightness,
//! contrast), geometric (scale, shift, rotation about the centre) and a horizontal flip that
//! swaps `blink_left` and `blink_right`. Training draws them at random (`facepilot-data`'s
//! `augment`); inference's extra views use fixed ones (a zoom, the mirror).

/// One clip's augmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augment {
    /// Mirror left–right.
    pub flip: bool,
    /// Added to every value (in normalised units).
    pub brightness: f32,
    /// Multiplies every value.
    pub contrast: f32,
    /// Scale about the centre.
    pub scale: f32,
    /// Shift, fraction of the side.
    pub shift: (f32, f32),
    /// Rotation, radians.
    pub rotation: f32,
}

impl Augment {
    /// No change.
    pub fn identity() -> Self {
        Self { flip: false, brightness: 0.0, contrast: 1.0, scale: 1.0, shift: (0.0, 0.0), rotation: 0.0 }
    }

    /// Applies it to `frames` (`[T, 3, S, S]`, CHW per frame). A flip changes the label too:
    /// see [`crate::mirrored`].
    pub fn apply(&self, frames: &mut [f32], size: usize) {
        let plane = size * size;
        let (sn, cs) = self.rotation.sin_cos();
        let c = (size as f32 - 1.0) / 2.0;
        let mut src = vec![0f32; plane];
        for ch in frames.chunks_exact_mut(plane) {
            src.copy_from_slice(ch);
            for y in 0..size {
                for x in 0..size {
                    // Inverse map: output pixel → source pixel (nearest, edges clamped).
                    let (mut u, v) =
                        (x as f32 - c - self.shift.0 * size as f32, y as f32 - c - self.shift.1 * size as f32);
                    if self.flip {
                        u = -u;
                    }
                    let (su, sv) = ((u * cs + v * sn) / self.scale + c, (-u * sn + v * cs) / self.scale + c);
                    let (sx, sy) = (su.round().clamp(0.0, c * 2.0) as usize, sv.round().clamp(0.0, c * 2.0) as usize);
                    ch[y * size + x] = src[sy * size + sx] * self.contrast + self.brightness;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flip_mirrors_pixels_and_identity_changes_nothing() {
        let size = 4;
        let mut frames: Vec<f32> = (0..3 * size * size).map(|i| i as f32).collect();
        let orig = frames.clone();
        Augment { flip: true, ..Augment::identity() }.apply(&mut frames, size);
        for y in 0..size {
            for x in 0..size {
                assert_eq!(frames[y * size + x], orig[y * size + (size - 1 - x)]);
            }
        }
        let mut same = orig.clone();
        Augment::identity().apply(&mut same, size);
        assert_eq!(same, orig);
    }
}
