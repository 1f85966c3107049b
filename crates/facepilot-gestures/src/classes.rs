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

/// Gestures beyond DESIGN §2's classes that the renderer and the synthetic actor can perform, for
/// the custom classes an enrollment adds (`enroll --gestures …,eyes_closed`): both eyes held
/// shut for a second, which users of face-gesture controllers ask for. Their ids follow
/// [`CLASSES`]' (`eyes_closed` is 11).
pub const CUSTOM_GESTURES: [&str; 1] = ["eyes_closed"];

/// The name of gesture id `id`: [`CLASSES`], then [`CUSTOM_GESTURES`].
pub fn gesture_name(id: usize) -> Option<&'static str> {
    CLASSES.iter().chain(CUSTOM_GESTURES.iter()).nth(id).copied()
}

/// The id of a gesture the actor can perform: a class of [`CLASSES`] or a [`CUSTOM_GESTURES`] one.
pub fn gesture_id(name: &str) -> Option<usize> {
    CLASSES.iter().chain(CUSTOM_GESTURES.iter()).position(|c| *c == name)
}

/// The class a horizontally flipped clip of class `names[label]` shows, as an index into the
/// same list `names` (a data set's or a model's classes, not necessarily all 11):
/// `blink_left` ⇄ `blink_right`, every other class itself; `None` when the mirrored class is not
/// in the list (a lone blink: such a clip must not be flipped). A wink flips side too, but
/// `wink` has no side in the label set.
pub fn mirrored<S: AsRef<str>>(names: &[S], label: usize) -> Option<usize> {
    let partner = match names.get(label)?.as_ref() {
        "blink_left" => "blink_right",
        "blink_right" => "blink_left",
        _ => return Some(label),
    };
    names.iter().position(|n| n.as_ref() == partner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flip_swaps_only_the_blinks() {
        let m = |i| mirrored(&CLASSES, i).unwrap();
        assert_eq!(m(class_id("blink_left").unwrap()), class_id("blink_right").unwrap());
        assert_eq!(m(class_id("blink_right").unwrap()), class_id("blink_left").unwrap());
        for (i, name) in CLASSES.iter().enumerate() {
            if !name.starts_with("blink_") {
                assert_eq!(m(i), i, "{name}");
            }
            assert_eq!(m(m(i)), i);
        }
    }

    #[test]
    fn custom_gestures_follow_the_classes() {
        assert_eq!(gesture_id("eyes_closed"), Some(11));
        assert_eq!(gesture_name(11), Some("eyes_closed"));
        assert_eq!(gesture_name(1), Some("smile"));
        assert_eq!(gesture_name(12), None);
        assert_eq!(gesture_id("dance"), None);
    }

    #[test]
    fn the_swap_is_by_name_in_the_list_given() {
        // FaceGest's 10 (no neutral): blink_right is at 4, blink_left at 3.
        let ten = &CLASSES[1..];
        assert_eq!(mirrored(ten, 4), Some(3));
        assert_eq!(mirrored(ten, 3), Some(4));
        assert_eq!(mirrored(ten, 5), Some(5), "mouth_open stays itself");
        // A lone blink has no mirror class in the list; out of range has no class at all.
        assert_eq!(mirrored(&["neutral", "blink_left"], 1), None);
        assert_eq!(mirrored(&["neutral"], 3), None);
    }
}
