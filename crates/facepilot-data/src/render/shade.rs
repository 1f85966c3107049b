//! The face's surface at a point of face coordinates: the outline, skin, eyes, brows, mouth,
//! teeth, hair, glasses and beard of the identity under the frame's expression, shaded as a
//! head-shaped ellipsoid under the clip's light.

use super::Scene;
use crate::face::{Beard, BeardStyle, Expression, Identity};

impl Scene {
    /// The colour of the head at face coordinates (u, v), or `None` outside it.
    pub(super) fn shade(&self, u: f32, v: f32, e: &Expression) -> Option<[f32; 3]> {
        let id = &self.identity;
        // Features move with small head turns and nods.
        let (fu, fv) = (u - e.yaw * 0.08, v - e.pitch * 0.06);
        // Face outline: wider low down when the cheeks are puffed, narrower at the chin.
        // A dropped jaw lowers the chin: the lower face grows longer.
        let vo = if v > 0.0 { v / (1.0 + 0.12 * e.mouth_open) } else { v };
        let lower = smoothstep(0.0, 0.6, vo);
        let w = id.face_w
            * (1.0 + 0.40 * e.puff * lower * (1.0 - smoothstep(0.6, 1.0, vo)))
            * (1.0 - id.chin_taper * vo.max(0.0).powi(2));
        let r2 = (u / w).powi(2) + vo.powi(2);
        let hair_r2 = (u / (id.face_w * 1.12)).powi(2) + ((v + 0.12) / 1.05).powi(2);
        let in_face = r2 <= 1.0;
        if !in_face {
            let hair_here = match id.hair_style {
                0 => hair_r2 <= 1.0 && v < 0.1,
                1 => {
                    hair_r2 <= 1.0 || (u.abs() < id.face_w * 1.15 && v < 0.9 && v > -0.2 && u.abs() > id.face_w * 0.85)
                }
                _ => hair_r2 <= 1.0 && v < -0.55,
            };
            return hair_here.then(|| self.lit(id.hair, u, v, 0.6));
        }
        // Hairline over the forehead.
        if id.hair_style != 2 && v < -0.62 + 0.08 * (u * 3.0).sin() {
            return Some(self.lit(id.hair, u, v, 0.6));
        }
        let mut c = id.skin;
        // Puffed cheeks: rounder, lighter cheeks.
        for side in [-1.0f32, 1.0] {
            let d = ((fu - side * 0.42 * id.face_w / 0.78).powi(2) + (fv - 0.22).powi(2)).sqrt();
            if e.puff > 0.0 && d < 0.32 {
                c = mix(c, [1.0, 0.72, 0.68], 0.5 * e.puff * (1.0 - d / 0.32)); // round, flushed cheeks
            }
        }
        // Beard: over the lips' surroundings, the jaw and the chin; the lips are drawn over it.
        if let Some(b) = &id.beard {
            let k = beard_cover(b, id, fu / w, fu, fv, u, v);
            if k > 0.0 {
                c = mix(c, b.tone, k);
            }
        }
        // Nose: a shaded ridge and nostrils.
        let nose_tip = id.nose_tip_y();
        if fu.abs() < 0.025 && fv > id.eye_y + 0.08 && fv < nose_tip {
            c = scale(c, 0.88);
        }
        for side in [-1.0f32, 1.0] {
            if (fu - side * 0.05).powi(2) / 0.0012 + (fv - nose_tip).powi(2) / 0.0005 <= 1.0 {
                c = scale(c, 0.45);
            }
        }
        // Eyes (index 0 = image-left), cheek raise under them, brows above.
        for (i, side) in [(0usize, -1.0f32), (1, 1.0)] {
            let ex = side * id.eye_dx;
            let squint = e.cheek_raise[i];
            let open = (e.eye_open[i] * (1.0 - 0.7 * squint)).clamp(0.0, 1.0);
            let (du, dv) = (fu - ex, fv - id.eye_y);
            let h = id.eye_h * open.max(0.06) * (1.0 + 0.6 * e.brow_raise); // raised brows widen the eyes
            if (du / id.eye_w).powi(2) + (dv / h).powi(2) <= 1.0 {
                if open < 0.15 {
                    c = scale(id.skin, 0.55); // a shut lid: a dark lash line
                } else {
                    c = [0.93, 0.93, 0.9];
                    let ir = id.eye_h * 0.9;
                    if (du - e.yaw * 0.02).powi(2) + dv.powi(2) <= ir * ir {
                        c = id.iris;
                        if (du - e.yaw * 0.02).powi(2) + dv.powi(2) <= (ir * 0.45).powi(2) {
                            c = [0.03, 0.03, 0.03];
                        }
                    }
                }
            } else if (du / (id.eye_w * 1.15)).powi(2) + (dv / (h + 0.02)).powi(2) <= 1.0 {
                c = scale(id.skin, 0.8); // eyelid rim
            }
            // Raised cheek: a bulge with a crease under the eye.
            if squint > 0.0 {
                let cd = (du / (id.eye_w * 1.3)).powi(2) + ((dv - id.eye_h - 0.07) / 0.06).powi(2);
                if cd <= 1.0 {
                    c = mix(c, scale(id.skin, 0.7), squint * (1.0 - cd) * 0.8);
                }
            }
            // Brow: a thick arc, up when raised, down and in when frowning.
            // Raised, they also arch higher in the middle.
            let lift = 0.18 * e.brow_raise - 0.09 * e.brow_lower;
            let inner = -side * du; // > 0 towards the nose
            let by = id.eye_y - id.brow_gap - lift + 0.1 * e.brow_lower * inner.max(0.0) / id.eye_w
                - (0.03 + 0.04 * e.brow_raise) * (1.0 - (du / (id.eye_w * 1.3)).powi(2));
            if du.abs() < id.eye_w * 1.3 && (fv - by).abs() < id.brow_thick * (1.0 + 0.6 * e.brow_lower) {
                c = scale(id.hair, 0.9);
            }
            // Glasses: a ring around each eye and a bridge.
            if id.glasses {
                let g = ((du / (id.eye_w * 1.6)).powi(2) + (dv / (id.eye_h * 2.2)).powi(2)).sqrt();
                if (g - 1.0).abs() < 0.08 {
                    c = [0.1, 0.1, 0.12];
                }
            }
        }
        // Raised brows wrinkle the forehead; lowered ones crease between the brows.
        let brow_y = id.eye_y - id.brow_gap;
        if e.brow_raise > 0.2 && fu.abs() < id.eye_dx + id.eye_w {
            for k in [0.07f32, 0.12] {
                let y = brow_y - 0.18 * e.brow_raise - k - 0.02 * (fu * 4.0).cos();
                if (fv - y).abs() < 0.012 {
                    c = mix(c, scale(id.skin, 0.6), e.brow_raise);
                }
            }
        }
        if e.brow_lower > 0.2 && (fu.abs() - 0.035).abs() < 0.016 && fv > brow_y - 0.14 && fv < brow_y + 0.03 {
            c = mix(c, scale(id.skin, 0.45), e.brow_lower);
        }
        if id.glasses && fu.abs() < id.eye_dx - id.eye_w * 1.5 && (fv - id.eye_y).abs() < 0.012 {
            c = [0.1, 0.1, 0.12];
        }
        // Mouth, as real ones look at this size:
        // - a smile widens the mouth, lifts its corners and parts the lips on a tall band of
        //   upper teeth, dark at the corners; a laugh (a smile with the jaw dropped) stretches it
        //   wider still and bares the lower teeth too;
        // - a dropped jaw opens a tall, rounder mouth (the lips draw in at the sides);
        // - a frown pulls the corners well down;
        // - a lip bite narrows the mouth and sets the upper front teeth, not the whole row, on
        //   the lower lip, drawn in under them: the lips stay closed at the sides.
        let smile = e.smile.max(0.0);
        let laugh = (smile * e.mouth_open).min(1.0);
        let mw = id.mouth_w
            * (1.0 - 0.4 * e.puff)
            * (1.0 + 0.35 * smile + 0.3 * laugh)
            * (1.0 - 0.35 * e.mouth_open * (1.0 - smile))
            * (1.0 - 0.2 * e.lip_bite);
        // A smile deepens the folds from the nose wings to past the mouth corners.
        if e.smile > 0.1 {
            let (v0, v1) = (nose_tip - 0.02, id.mouth_y - 0.12 * e.smile + 0.06);
            if fv > v0 && fv < v1 {
                let s = (fv - v0) / (v1 - v0);
                let along = 0.1 + (mw + 0.04 - 0.1) * s + 0.035 * (s * std::f32::consts::PI).sin();
                let d = (fu.abs() - along).abs();
                if d < 0.025 {
                    c = mix(c, scale(id.skin, 0.58), e.smile.min(1.0) * (1.0 - d / 0.025));
                }
            }
        }
        if fu.abs() < mw * 1.05 {
            let t = (fu / mw).clamp(-1.0, 1.0);
            let centre = id.mouth_y - e.smile * 0.16 * t * t + 0.04 * e.smile;
            let gap = (0.25 * e.mouth_open + 0.13 * smile * smile) * (1.0 - t * t).max(0.0).sqrt();
            let lip = 0.034 * (1.0 - 0.5 * e.puff) * (1.0 - t * t).max(0.2);
            let dv = fv - centre;
            let bite = e.lip_bite * (1.0 - (t / 0.55).powi(2)).max(0.0).sqrt();
            let top = -gap * 0.35; // the upper lip's lower edge
            let teeth_end = top + 0.07 * bite;
            let lower_top = if bite > 0.15 { (gap * 0.65).max(teeth_end + 0.012) } else { gap * 0.65 };
            let lower_end = lower_top + lip * 1.3 * (1.0 - 0.6 * e.lip_bite);
            if fu.abs() <= mw {
                if dv > top - lip && dv <= top {
                    c = id.lips; // upper lip
                } else if bite > 0.15 && dv > top && dv < teeth_end {
                    c = [0.95, 0.93, 0.88]; // upper teeth on the lower lip
                } else if bite > 0.15 && dv >= teeth_end && dv < lower_top {
                    c = scale(id.lips, 0.45); // the shadow the teeth cast on the lip
                } else if gap > 0.004 && dv > top && dv < gap * 0.65 {
                    // The open mouth: upper teeth (a smile's reach nearly to the lower lip, but
                    // not into the corners), then the dark inside; a laugh bares the lower teeth.
                    let upper_teeth = dv < top + 0.025 + 0.085 * smile && t.abs() < 0.85;
                    let lower_teeth = laugh > 0.1 && dv > gap * 0.65 - 0.04 * laugh && t.abs() < 0.75;
                    c = if upper_teeth || lower_teeth { [0.92, 0.9, 0.85] } else { [0.25, 0.05, 0.06] };
                } else if dv >= lower_top && dv < lower_end {
                    c = if bite > 0.15 { scale(id.lips, 0.8) } else { id.lips }; // lower lip
                }
            }
            if e.lip_bite > 0.3 && fu.abs() < mw * 0.7 && (dv - lower_end - 0.045).abs() < 0.012 {
                c = mix(c, scale(id.skin, 0.6), e.lip_bite); // the bunched chin's crease
            }
        }
        Some(self.lit(c, u, v, 1.0))
    }

    /// Lambert shading of a head-shaped ellipsoid under the clip's light.
    fn lit(&self, c: [f32; 3], u: f32, v: f32, gloss: f32) -> [f32; 3] {
        let id = &self.identity;
        let (nx, ny) = (u / id.face_w, v);
        let nz = (1.0 - (nx * nx + ny * ny).min(1.0)).sqrt();
        let a = self.lighting.azimuth_deg.to_radians();
        let (lx, ly, lz) = (a.cos() * 0.7, -a.sin() * 0.7, 0.7);
        let lambert = (nx * lx + ny * ly + nz * lz).max(0.0);
        scale(c, (0.45 + 0.75 * lambert) * gloss.max(0.6))
    }
}

/// How much of the skin a beard hides at feature coordinates (fu, fv), 0–1; `nu` is fu over the
/// face's half width there (±1 at the outline, so a beard follows a puffed cheek outwards), and
/// (u, v), the face coordinates, hold its grain still on the face.
fn beard_cover(b: &Beard, id: &Identity, nu: f32, fu: f32, fv: f32, u: f32, v: f32) -> f32 {
    // The upper edge: just above the upper lip in the middle, rising along the cheeks to the
    // sideburns at the outline; the cheeks under the eyes stay bare.
    let top = id.mouth_y - 0.07 - 0.34 * nu * nu;
    let mut k = smoothstep(top, top + 0.06, fv);
    if b.style == BeardStyle::Goatee {
        // Moustache and chin: only around the mouth.
        k *= 1.0 - smoothstep(id.mouth_w * 1.0, id.mouth_w * 1.25, fu.abs());
    }
    // Hair is not flat: a grain about a pixel wide at the sizes we train on.
    let grain = hash2((u * 45.0).floor() as i32, (v * 45.0).floor() as i32);
    (k * b.density * (0.7 + 0.6 * grain)).min(1.0)
}

/// A repeatable pseudo-random value in 0–1 for an integer cell.
fn hash2(x: i32, y: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x9E37_79B1) ^ (y as u32).wrapping_mul(0x85EB_CA77);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    (h & 0xFFFF) as f32 / 65535.0
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn scale(a: [f32; 3], k: f32) -> [f32; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clip::apply_gesture;
    use crate::rng::Rng;

    fn face(class: &str) -> Expression {
        let mut e = Expression::neutral();
        apply_gesture(&mut e, class, 1.0, 1.0);
        e
    }

    /// Near-white, whatever the light's colour: teeth (lips, skin and the mouth's inside are red).
    fn looks_like_teeth(c: [f32; 3]) -> bool {
        c[1] / c[0] > 0.85 && c[2] / c[0] > 0.85
    }

    /// What the mouth shows down its middle: (teeth samples, dark-inside samples).
    fn mouth_column(scene: &Scene, e: &Expression) -> (usize, usize) {
        let y = scene.identity.mouth_y;
        let (mut teeth, mut inside) = (0, 0);
        for k in 0..150 {
            let c = scene.shade(0.0, y - 0.1 + k as f32 * 0.002, e).unwrap();
            if looks_like_teeth(c) {
                teeth += 1;
            } else if c[1] / c[0] < 0.3 {
                inside += 1;
            }
        }
        (teeth, inside)
    }

    #[test]
    fn a_lip_bite_shows_teeth_on_the_lip_and_a_smile_parts_the_lips() {
        for seed in 0..20 {
            let mut scene = Scene::new(Identity::new(seed), &mut Rng::new(seed));
            scene.identity.beard = None; // a grey beard reads as teeth here
            assert_eq!(mouth_column(&scene, &face("neutral")), (0, 0), "seed {seed}");
            let (teeth, inside) = mouth_column(&scene, &face("lip_bite"));
            assert!(teeth >= 30 && inside == 0, "seed {seed}: lip bite {teeth} {inside}");
            let (teeth, inside) = mouth_column(&scene, &face("smile"));
            assert!(teeth > 0 && inside > 0, "seed {seed}: smile {teeth} {inside}");
            let (_, inside) = mouth_column(&scene, &face("mouth_open"));
            assert!(inside >= 30, "seed {seed}: mouth open {inside}");
        }
    }

    /// How wide the teeth show across the mouth (face units): the widest row of teeth samples.
    fn teeth_width(scene: &Scene, e: &Expression) -> f32 {
        let y = scene.identity.mouth_y;
        (0..60)
            .map(|row| {
                let v = y - 0.06 + row as f32 * 0.003;
                let teeth = (0..300)
                    .filter(|&k| scene.shade(-0.6 + k as f32 * 0.004, v, e).is_some_and(looks_like_teeth))
                    .count();
                teeth as f32 * 0.004
            })
            .fold(0.0, f32::max)
    }

    /// Real broad smiles show a wide band of upper teeth; a real lip bite shows the front teeth
    /// only (our smile was a thin slit and our lip bite a full row, so real smiles read as lip
    /// bites); a dropped jaw makes a rounder mouth and a longer face.
    #[test]
    fn a_smile_bares_a_wide_row_of_teeth_a_lip_bite_only_the_front_ones() {
        for seed in 0..20 {
            let mut scene = Scene::new(Identity::new(seed), &mut Rng::new(seed));
            scene.identity.beard = None;
            let (smile, bite) = (teeth_width(&scene, &face("smile")), teeth_width(&scene, &face("lip_bite")));
            assert!(
                smile > 2.0 * bite && bite > 0.1,
                "seed {seed}: teeth {smile} wide in a smile, {bite} in a lip bite"
            );
            let chin = |e: &Expression| (0..400).filter(|&k| scene.shade(0.0, k as f32 * 0.003, e).is_some()).count();
            assert!(chin(&face("mouth_open")) > chin(&face("neutral")) + 10, "seed {seed}: the jaw drops");
        }
    }

    #[test]
    fn a_smile_deepens_the_folds_beside_the_mouth() {
        for seed in 0..20 {
            let scene = Scene::new(Identity::new(seed), &mut Rng::new(seed));
            let id = &scene.identity;
            let v = (id.nose_tip_y() + id.mouth_y) / 2.0;
            let darkest = |e: &Expression| {
                (0..100)
                    .map(|k| {
                        let u = k as f32 * 0.005;
                        let (a, b) = (scene.shade(u, v, e).unwrap(), scene.shade(u, v, &face("neutral")).unwrap());
                        (a[0] + a[1] + a[2]) / (b[0] + b[1] + b[2])
                    })
                    .fold(f32::INFINITY, f32::min)
            };
            assert!(darkest(&face("smile")) < 0.8, "seed {seed}");
            assert!(darkest(&face("lip_bite")) > 0.99, "seed {seed}");
        }
    }

    #[test]
    fn a_beard_grows_on_the_jaw_chin_and_lip_and_leaves_the_cheeks_and_outline_alone() {
        for seed in 0..10 {
            for style in [BeardStyle::Stubble, BeardStyle::Full, BeardStyle::Goatee] {
                let mut scene = Scene::new(Identity::new(seed), &mut Rng::new(seed));
                let shaven = scene.clone();
                let b = Beard { style, density: 0.8, tone: [0.1, 0.08, 0.06] };
                scene.identity.beard = Some(b);
                let id = &scene.identity;
                let at = |nu: f32, v: f32| beard_cover(&b, id, nu, nu * id.face_w, v, nu * id.face_w, v);
                assert!(at(0.0, 0.85) > 0.3, "seed {seed} {style:?}: chin");
                assert!(at(0.0, id.mouth_y - 0.06) > 0.0, "seed {seed} {style:?}: moustache");
                assert_eq!(at(0.5, id.eye_y + 0.2), 0.0, "seed {seed} {style:?}: cheek under the eye");
                let jaw = at(0.85, 0.6);
                assert_eq!(jaw > 0.3, style != BeardStyle::Goatee, "seed {seed} {style:?}: jaw {jaw}");
                // A beard is on the face, never a wider face: the outline is the shaven one.
                for e in [face("neutral"), face("puff_cheeks")] {
                    for k in 0..200 {
                        let (u, v) = (-1.0 + k as f32 * 0.01, 0.3 + (k % 7) as f32 * 0.1);
                        assert_eq!(scene.shade(u, v, &e).is_some(), shaven.shade(u, v, &e).is_some());
                    }
                }
            }
        }
    }

    #[test]
    fn camouflage_paints_the_background_the_colour_of_the_beard_or_else_the_skin() {
        for seed in 0..40 {
            let mut scene = Scene::new(Identity::with_beard_chance(seed, 0.5), &mut Rng::new(seed));
            let before = scene.clone();
            scene.camouflage(&mut Rng::new(seed + 1));
            let id = &scene.identity;
            let base = id.beard.map_or(id.skin, |b| b.tone);
            for end in scene.background {
                for k in 0..3 {
                    assert!((end[k] - base[k]).abs() <= 0.2 * base[k] + 0.05, "seed {seed}: {end:?} against {base:?}");
                }
            }
            // Only the background: the face, light and framing stay.
            let e = face("neutral");
            assert_eq!(scene.shade(0.1, 0.5, &e), before.shade(0.1, 0.5, &e));
            assert_eq!((scene.center, scene.scale, scene.noise), (before.center, before.scale, before.noise));
        }
    }
}
