//! A synthetic subject (a seeded identity) and the expression it shows in one frame.

use serde::Serialize;

use crate::rng::Rng;

/// The chance that a subject has a beard (`Identity::new`).
pub const BEARD_CHANCE: f32 = 0.35;

/// What stays the same for a person across clips.
#[derive(Debug, Clone, Serialize)]
pub struct Identity {
    /// Seed it was drawn from.
    pub seed: u64,
    /// Face half width (half height is 1).
    pub face_w: f32,
    /// How much the face narrows towards the chin.
    pub chin_taper: f32,
    /// Skin colour (linear 0–1 RGB).
    pub skin: [f32; 3],
    /// Eye height (negative is up), half distance between the eyes, eye half width/height.
    pub eye_y: f32,
    /// Half distance between the eyes.
    pub eye_dx: f32,
    /// Eye half width.
    pub eye_w: f32,
    /// Eye half height when open.
    pub eye_h: f32,
    /// Iris colour.
    pub iris: [f32; 3],
    /// Brow height above the eye, thickness.
    pub brow_gap: f32,
    /// Brow thickness.
    pub brow_thick: f32,
    /// Nose length.
    pub nose_len: f32,
    /// Mouth height and half width.
    pub mouth_y: f32,
    /// Mouth half width.
    pub mouth_w: f32,
    /// Lip colour.
    pub lips: [f32; 3],
    /// Hair colour and style (0 short, 1 long, 2 very short).
    pub hair: [f32; 3],
    /// Hair style.
    pub hair_style: u8,
    /// Wears glasses.
    pub glasses: bool,
    /// Facial hair, if any.
    pub beard: Option<Beard>,
}

/// How a beard covers the lower face.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum BeardStyle {
    /// Short stubble over the jaw, chin and upper lip: the skin shows through.
    Stubble,
    /// A full beard: jaw, chin, upper lip and up the sides to the sideburns.
    Full,
    /// Moustache and chin only; the jaw is bare.
    Goatee,
}

/// Facial hair: where it grows, how dense and what colour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Beard {
    /// Where it grows.
    pub style: BeardStyle,
    /// How much of the skin it hides where it grows, 0–1.
    pub density: f32,
    /// Its colour (linear RGB): the hair's, often darker, sometimes greyer.
    pub tone: [f32; 3],
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

impl Identity {
    /// Draws an identity from a seed; about a third of them have a beard.
    pub fn new(seed: u64) -> Self {
        Self::with_beard_chance(seed, BEARD_CHANCE)
    }

    /// Draws an identity from a seed with a beard at chance `beards` (0–1). The same seed gives
    /// the same face whatever `beards` is, and a beard at chance p is there at every chance above p.
    pub fn with_beard_chance(seed: u64, beards: f32) -> Self {
        let mut r = Rng::new(seed ^ 0x1D);
        let skin = mix([0.96, 0.80, 0.69], [0.36, 0.22, 0.15], r.unit().powf(1.2));
        let skin = [skin[0] * r.range(0.95, 1.05), skin[1], skin[2] * r.range(0.93, 1.05)];
        let hair_palette =
            [[0.08, 0.06, 0.05], [0.30, 0.18, 0.09], [0.55, 0.38, 0.20], [0.80, 0.68, 0.45], [0.55, 0.55, 0.55]];
        let iris_palette = [[0.25, 0.15, 0.08], [0.20, 0.35, 0.55], [0.30, 0.45, 0.25], [0.12, 0.08, 0.05]];
        let mut id = Self {
            seed,
            face_w: r.range(0.70, 0.86),
            chin_taper: r.range(0.15, 0.35),
            skin,
            eye_y: r.range(-0.20, -0.08),
            eye_dx: r.range(0.28, 0.38),
            eye_w: r.range(0.11, 0.15),
            eye_h: r.range(0.055, 0.08),
            iris: iris_palette[r.below(iris_palette.len())],
            brow_gap: r.range(0.11, 0.16),
            brow_thick: r.range(0.022, 0.045),
            nose_len: r.range(0.16, 0.26),
            mouth_y: r.range(0.40, 0.50),
            mouth_w: r.range(0.24, 0.32),
            lips: mix(skin, [0.65, 0.25, 0.28], r.range(0.45, 0.75)),
            hair: hair_palette[r.below(hair_palette.len())],
            hair_style: r.below(3) as u8,
            glasses: r.chance(0.3),
            beard: None,
        };
        // Drawn after the rest so that adding beards left every other feature of a subject as it was.
        if r.chance(beards.clamp(0.0, 1.0)) {
            let style = [BeardStyle::Stubble, BeardStyle::Full, BeardStyle::Goatee][r.below(3)];
            let density = match style {
                BeardStyle::Stubble => r.range(0.25, 0.45),
                _ => r.range(0.55, 0.9),
            };
            let mut tone = mix([0.0; 3], id.hair, r.range(0.65, 1.0)); // the hair's, darker
            if r.chance(0.2) {
                tone = mix(tone, [0.62, 0.62, 0.6], r.range(0.4, 0.8));
            }
            id.beard = Some(Beard { style, density, tone });
        }
        id
    }

    /// Height of the nose tip (the nostrils), in face coordinates.
    pub fn nose_tip_y(&self) -> f32 {
        self.eye_y + 0.08 + self.nose_len
    }
}

/// One frame's facial state; 0 is relaxed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Expression {
    /// Openness of the image-left and image-right eye (1 open, 0 shut).
    pub eye_open: [f32; 2],
    /// Cheek raise under each eye (a wink's squint), 0–1.
    pub cheek_raise: [f32; 2],
    /// Brows up (raise) 0–1.
    pub brow_raise: f32,
    /// Brows down and in (frown) 0–1.
    pub brow_lower: f32,
    /// Mouth corners up (+) or down (−), −1–1.
    pub smile: f32,
    /// Jaw drop, 0–1.
    pub mouth_open: f32,
    /// Cheeks puffed (lower face wider, lips pressed), 0–1.
    pub puff: f32,
    /// Upper teeth on the lower lip, 0–1.
    pub lip_bite: f32,
    /// Head roll, radians (positive tilts the head towards image-right).
    pub roll: f32,
    /// Small head turn (−1–1) and nod (−1–1): shift the features.
    pub yaw: f32,
    /// Nod.
    pub pitch: f32,
    /// A hand held over the face (a resting face's, e.g. over the mouth while crying).
    pub hand: Option<Hand>,
}

/// A hand in front of the face, in face coordinates: the palm's centre, the fingers' direction
/// (radians from straight up), its size (palm to fingertips, face half heights) and its skin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Hand {
    /// Palm centre, face coordinates.
    pub u: f32,
    /// See [`Hand::u`].
    pub v: f32,
    /// Fingers' direction, radians from up (positive: towards image-right).
    pub angle: f32,
    /// Palm to fingertips, face half heights.
    pub size: f32,
    /// Skin colour, linear RGB.
    pub tone: [f32; 3],
}

impl Expression {
    /// Relaxed, both eyes open.
    pub fn neutral() -> Self {
        Self { eye_open: [1.0, 1.0], ..Default::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_beard_chance_changes_the_beard_and_nothing_else() {
        let bearded = (0..200).filter(|&s| Identity::new(s).beard.is_some()).count();
        assert!((50..=90).contains(&bearded), "{bearded} of 200 bearded at chance {BEARD_CHANCE}");
        for seed in 0..50 {
            let (none, all, usual) =
                (Identity::with_beard_chance(seed, 0.0), Identity::with_beard_chance(seed, 1.0), Identity::new(seed));
            assert!(none.beard.is_none() && all.beard.is_some(), "seed {seed}");
            // A subject bearded at the usual chance keeps the same beard at a higher one.
            if usual.beard.is_some() {
                assert_eq!(usual.beard, Identity::with_beard_chance(seed, 0.7).beard, "seed {seed}");
            }
            let shaven = |mut id: Identity| {
                id.beard = None;
                format!("{id:?}")
            };
            assert_eq!(shaven(none), shaven(all), "seed {seed}");
        }
    }
}
