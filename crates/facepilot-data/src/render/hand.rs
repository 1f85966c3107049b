//! A hand over the face: a palm and four fingers side by side (a hand held to the mouth and
//! nose, as a crying or thinking person holds it), shaded under the clip's light. Real users do
//! this at rest; the recognizer must read it as no gesture.

use super::Scene;
use crate::face::Hand;

impl Scene {
    /// The hand's colour at face coordinates (u, v), or `None` off it.
    pub(super) fn hand(&self, h: &Hand, u: f32, v: f32) -> Option<[f32; 3]> {
        // Hand coordinates: x across the fingers, y along them (up is negative, as in v).
        let (s, c) = h.angle.sin_cos();
        let (du, dv) = (u - h.u, v - h.v);
        let x = (du * c + dv * s) / h.size;
        let y = (-du * s + dv * c) / h.size;
        // The palm: a rounded box below the fingers.
        let palm = (x / 0.26).powi(2) + ((y - 0.12) / 0.24).powi(2) <= 1.0;
        // Fingers: four rounded strips above the palm, the middle ones longest; the gaps
        // between them are dark creases.
        let mut on = palm;
        let mut crease = false;
        for (k, len) in [0.42f32, 0.5, 0.48, 0.38].into_iter().enumerate() {
            let fx = -0.195 + 0.13 * k as f32;
            let half = 0.058;
            let (ax, top) = ((x - fx).abs(), -len);
            if ax < half && y < 0.05 && y > top + half {
                on = true;
                crease |= ax > half * 0.8;
            } else if (x - fx).powi(2) + (y - top - half).powi(2) < half * half {
                on = true;
            }
        }
        if !on {
            return None;
        }
        let base = if crease { h.tone.map(|t| t * 0.7) } else { h.tone };
        // The hand is nearer the light than the face behind it: a flat, bright shading.
        let a = self.lighting.azimuth_deg.to_radians();
        let lambert = 0.75 + 0.2 * (x * a.cos() - y * a.sin()).clamp(-1.0, 1.0);
        Some(base.map(|t| t * lambert))
    }
}
