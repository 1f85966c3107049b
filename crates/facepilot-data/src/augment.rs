//! Training augmentation: a random `Augment` per clip (photometric jitter, small
//! scale/shift/rotation, a flip half the time), applied by `facepilot-gestures`' warp.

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
