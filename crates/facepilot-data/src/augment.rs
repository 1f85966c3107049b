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
