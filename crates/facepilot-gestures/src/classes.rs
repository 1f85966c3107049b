//! The gesture classes (DESIGN §2) and the label swap a horizontal flip implies.

/// Class names in id order; `neutral` is 0.
pub const CLASSES: [&str; 11] = [
    "neutral",
    "smile",
    "frown",
    "raise_eyebrows",
    "blink_left",
    "blink_right",
    "mouth_open",
    "puff_cheeks",
    "lip_bite",
    "wink",
    "head_tilt",
];

/// The class id of a name.
pub fn class_id(name: &str) -> Option<usize> {
    CLASSES.iter().position(|c| *c == name)
}

/// The label of a horizontally flipped clip: `blink_left` ⇄ `blink_right`, others unchanged.
/// (A wink flips side too, but `wink` has no side in the label set.)
pub fn flipped(class: usize) -> usize {
    match CLASSES.get(class) {
        Some(&"blink_left") => 5,
        Some(&"blink_right") => 4,
        _ => class,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flip_swaps_only_the_blinks() {
        assert_eq!(flipped(class_id("blink_left").unwrap()), class_id("blink_right").unwrap());
        assert_eq!(flipped(class_id("blink_right").unwrap()), class_id("blink_left").unwrap());
        for (i, name) in CLASSES.iter().enumerate() {
            if !name.starts_with("blink_") {
                assert_eq!(flipped(i), i, "{name}");
            }
            assert_eq!(flipped(flipped(i)), i);
        }
    }
}
