//! The face renderer: signed-distance shapes in face coordinates, lit, over a cluttered
//! background, then sensor noise and blur. 2×2 supersampling keeps edges smooth at 112 px.
//!
//! Layout: this file (the clip's scene: lighting, background, clutter; a frame's pixels, noise
//! and blur), [`shade`] (the face's surface at a point: outline, features, beard, shading).

mod hand;
mod shade;

use serde::Serialize;

use crate::face::{Expression, Identity};
use crate::rng::Rng;

/// Lighting of a clip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Lighting {
    /// Direction the light comes from, degrees (0 = from image-right, 90 = from above).
    pub azimuth_deg: f32,
    /// Overall gain (0.5 dim … 1.4 bright).
    pub intensity: f32,
    /// Colour temperature, kelvin.
    pub kelvin: f32,
}

impl Lighting {
    /// A coarse label for per-condition accuracy: dim / normal / bright, warm / neutral / cool.
    pub fn condition(&self) -> String {
        let level = if self.intensity < 0.75 {
            "dim"
        } else if self.intensity > 1.15 {
            "bright"
        } else {
            "normal"
        };
        let tone = if self.kelvin < 4200.0 {
            "warm"
        } else if self.kelvin > 6300.0 {
            "cool"
        } else {
            "neutral"
        };
        format!("{level}-{tone}")
    }

    /// RGB multipliers of the colour temperature (a smooth fit of the blackbody locus).
    fn tint(&self) -> [f32; 3] {
        let t = ((self.kelvin - 6500.0) / 3500.0).clamp(-1.0, 1.0);
        [
            1.0 - 0.25 * t.max(0.0) + 0.12 * (-t).max(0.0),
            1.0 - 0.05 * t.abs(),
            1.0 + 0.25 * t.max(0.0) - 0.35 * (-t).max(0.0),
        ]
    }
}

#[derive(Debug, Clone, Copy)]
enum Clutter {
    Rect { x0: f32, y0: f32, x1: f32, y1: f32, c: [f32; 3] },
    Disc { x: f32, y: f32, r: f32, c: [f32; 3] },
}

/// Everything constant over a clip.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Who.
    pub identity: Identity,
    /// Light.
    pub lighting: Lighting,
    background: [[f32; 3]; 2],
    clutter: Vec<Clutter>,
    /// Face centre (fraction of the image) and half height (fraction of the side).
    pub center: (f32, f32),
    /// Face half height, fraction of the side.
    pub scale: f32,
    /// Sensor noise standard deviation (0–1 scale).
    pub noise: f32,
    /// Box-blur radius in pixels (0 = sharp).
    pub blur: u8,
}

impl Scene {
    /// Draws a scene for `identity` from `rng`.
    pub fn new(identity: Identity, rng: &mut Rng) -> Self {
        let lighting = Lighting {
            azimuth_deg: rng.range(0.0, 360.0),
            intensity: rng.range(0.5, 1.4),
            kelvin: rng.range(2800.0, 8000.0),
        };
        let bg = |r: &mut Rng| [r.range(0.1, 0.9), r.range(0.1, 0.9), r.range(0.1, 0.9)];
        let background = [bg(rng), bg(rng)];
        let clutter = (0..rng.below(7))
            .map(|_| {
                let c = bg(rng);
                if rng.chance(0.5) {
                    let (x, y) = (rng.unit(), rng.unit());
                    Clutter::Rect { x0: x, y0: y, x1: x + rng.range(0.05, 0.4), y1: y + rng.range(0.05, 0.4), c }
                } else {
                    Clutter::Disc { x: rng.unit(), y: rng.unit(), r: rng.range(0.03, 0.15), c }
                }
            })
            .collect();
        Self {
            identity,
            lighting,
            background,
            clutter,
            // A face crop: the face fills most of the frame, as after detection and cropping.
            center: (0.5 + rng.range(-0.03, 0.03), 0.5 + rng.range(-0.03, 0.03)),
            scale: rng.range(0.47, 0.53),
            noise: rng.range(0.0, 0.04),
            blur: if rng.chance(0.3) { 1 } else { 0 },
        }
    }

    /// Repaints the background near the colour of the lower face's edge (the beard's, else the
    /// skin's), so that the jaw's outline all but vanishes: a light beard before a wall of nearly
    /// its colour, which otherwise reads as a widened lower face (`gen --camouflage`).
    pub fn camouflage(&mut self, rng: &mut Rng) {
        let id = &self.identity;
        let base = id.beard.map_or(id.skin, |b| b.tone);
        let near = |r: &mut Rng| base.map(|c| (c * r.range(0.8, 1.2) + r.range(-0.04, 0.04)).clamp(0.02, 0.98));
        self.background = [near(rng), near(rng)];
    }

    fn background_at(&self, x: f32, y: f32) -> [f32; 3] {
        for c in self.clutter.iter().rev() {
            match *c {
                Clutter::Rect { x0, y0, x1, y1, c } if x >= x0 && x <= x1 && y >= y0 && y <= y1 => return c,
                Clutter::Disc { x: cx, y: cy, r, c } if (x - cx).powi(2) + (y - cy).powi(2) <= r * r => return c,
                _ => {}
            }
        }
        let [a, b] = self.background;
        let t = y.clamp(0.0, 1.0);
        [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
    }

    /// Renders one `size × size` RGB frame; `shift` moves the head (fraction of the side);
    /// `frame_seed` seeds the sensor noise.
    pub fn render(&self, e: &Expression, size: usize, shift: (f32, f32), frame_seed: u64) -> Vec<u8> {
        let mut img = vec![0f32; size * size * 3];
        let (cx, cy) = (self.center.0 + shift.0, self.center.1 + shift.1);
        let (sn, cs) = (-e.roll).sin_cos();
        let n = size as f32;
        for py in 0..size {
            for px in 0..size {
                let mut acc = [0f32; 3];
                for (ox, oy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let (x, y) = ((px as f32 + ox) / n, (py as f32 + oy) / n);
                    // Face coordinates: origin at the face centre, unit = face half height.
                    let (dx, dy) = ((x - cx) / self.scale, (y - cy) / self.scale);
                    let (u, v) = (dx * cs - dy * sn, dx * sn + dy * cs);
                    let hand = e.hand.and_then(|h| self.hand(&h, u, v));
                    let c = hand.or_else(|| self.shade(u, v, e)).unwrap_or_else(|| self.background_at(x, y));
                    for k in 0..3 {
                        acc[k] += c[k] * 0.25;
                    }
                }
                img[(py * size + px) * 3..][..3].copy_from_slice(&acc);
            }
        }
        // Light colour on everything, then blur and sensor noise.
        let tint = self.lighting.tint();
        for p in img.chunks_exact_mut(3) {
            for k in 0..3 {
                p[k] *= tint[k] * (0.35 + 0.65 * self.lighting.intensity);
            }
        }
        if self.blur > 0 {
            img = box_blur(&img, size, self.blur as usize);
        }
        let mut rng = Rng::new(frame_seed);
        img.iter()
            .map(|&v| {
                let v = v + self.noise * rng.normal();
                (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8
            })
            .collect()
    }
}

fn box_blur(img: &[f32], size: usize, r: usize) -> Vec<f32> {
    let mut out = vec![0f32; img.len()];
    for y in 0..size {
        for x in 0..size {
            let mut acc = [0f32; 3];
            let mut n = 0.0;
            for yy in y.saturating_sub(r)..(y + r + 1).min(size) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(size) {
                    for k in 0..3 {
                        acc[k] += img[(yy * size + xx) * 3 + k];
                    }
                    n += 1.0;
                }
            }
            for k in 0..3 {
                out[(y * size + x) * 3 + k] = acc[k] / n;
            }
        }
    }
    out
}
