//! Training's flip on a FaceGest-style folder of 10 classes (no `neutral`): a mirrored
//! `blink_right` is labelled `blink_left` by name, whatever the list's indices.

use facepilot_data::generate::{GenConfig, generate};
use facepilot_gestures::CLASSES;
use facepilot_train::step::{Variation, fill_batch};
use facepilot_train::{ClipSet, Sampling};

#[test]
fn a_flipped_blink_is_the_other_blink_in_a_ten_class_folder() {
    let dir = tempfile::tempdir().unwrap();
    let ten: Vec<String> = CLASSES[1..].iter().map(|s| s.to_string()).collect();
    let c = GenConfig {
        out: dir.path().join("facegest"),
        subjects: 1,
        first_subject: 0,
        clips_per_class: 1,
        frames: 8,
        size: 32,
        seed: 3,
        beards: None,
        camouflage: 0.0,
        classes: Some(ten.clone()),
        brow_lift: 0.0,
    };
    generate(&c, |_, _| {}).unwrap();
    // The folder's own classes: the 10 of FaceGest, in DESIGN order.
    let set = ClipSet::load(&c.out, None, 32, 4, &|_, _| {}).unwrap();
    assert_eq!(set.classes, ten);
    let at = |name: &str| set.classes.iter().position(|c| c == name).unwrap();
    let sampling = Sampling { frames: 4, stride: 1 };
    for (clip_of, may_become) in [
        ("blink_right", ["blink_right", "blink_left"]),
        ("blink_left", ["blink_left", "blink_right"]),
        ("mouth_open", ["mouth_open", "mouth_open"]),
    ] {
        let i = set.clips.iter().position(|c| c.label == at(clip_of)).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..64 {
            let (_, labels) =
                fill_batch(&set, sampling, &[i], Variation { augment: true, ..Variation::default() }, seed, true);
            let name = set.classes[labels[0] as usize].clone();
            assert!(may_become.contains(&name.as_str()), "a {clip_of} clip labelled {name}");
            seen.insert(name);
        }
        assert_eq!(seen.len(), if clip_of == "mouth_open" { 1 } else { 2 }, "{clip_of}: {seen:?}");
    }
}
