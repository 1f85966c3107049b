//! The folder loader's errors and skips, and split disjointness, on generated data.

use std::collections::HashSet;
use std::path::Path;

use facepilot_data::dataset::{DataError, load};
use facepilot_data::generate::{GenConfig, generate};
use facepilot_data::split;

fn make_set(dir: &Path, subjects: usize, frames: usize) {
    let c = GenConfig {
        out: dir.to_path_buf(),
        subjects,
        first_subject: 0,
        clips_per_class: 1,
        frames,
        size: 32,
        seed: 3,
        beards: None,
        camouflage: 0.0,
        classes: None,
        brow_lift: 0.0,
    };
    generate(&c, |_, _| {}).unwrap();
}

#[test]
fn a_generated_set_loads_with_subjects() {
    let d = tempfile::tempdir().unwrap();
    make_set(d.path(), 2, 8);
    let ds = load(d.path(), None, 8).unwrap();
    assert_eq!(ds.classes.len(), 11);
    assert_eq!(ds.clips.len(), 22);
    assert!(ds.skipped.is_empty());
    assert_eq!(ds.frame_size, Some((32, 32)));
    assert!(ds.clips.iter().all(|c| c.subject.is_some() && c.frames.len() == 8));
    let sel = vec!["wink".to_string(), "smile".to_string()];
    let sub = load(d.path(), Some(&sel), 8).unwrap();
    assert_eq!(sub.classes, sel);
    assert_eq!(sub.clips.len(), 4);
}

#[test]
fn bad_folders_are_errors_and_bad_clips_are_reported_skips() {
    let d = tempfile::tempdir().unwrap();
    make_set(d.path(), 1, 8);
    // An unknown class folder: an error naming it, unless --classes selects a subset.
    std::fs::create_dir_all(d.path().join("sneeze/c1")).unwrap();
    let e = load(d.path(), None, 8).unwrap_err();
    assert!(matches!(e, DataError::UnknownClasses { ref names, .. } if names == &["sneeze"]), "{e}");
    assert!(load(d.path(), Some(&["smile".into()]), 8).is_ok());
    std::fs::remove_dir_all(d.path().join("sneeze")).unwrap();
    // An empty clip, a short clip, an unreadable frame, a clip of another size: skipped.
    std::fs::create_dir_all(d.path().join("smile/empty")).unwrap();
    let short = d.path().join("frown/short");
    std::fs::create_dir_all(&short).unwrap();
    std::fs::copy(d.path().join("frown/s0000_frown_000/000.png"), short.join("000.png")).unwrap();
    let broken = d.path().join("wink/s0000_wink_000/003.png");
    std::fs::write(&broken, b"not a png").unwrap();
    let big = d.path().join("neutral/big");
    std::fs::create_dir_all(&big).unwrap();
    for t in 0..8 {
        image::RgbImage::new(40, 40).save(big.join(format!("{t:03}.png"))).unwrap();
    }
    let ds = load(d.path(), None, 8).unwrap();
    assert_eq!(ds.clips.len(), 10, "{:?}", ds.skipped);
    let reasons: Vec<String> = ds.skipped.iter().map(|(p, why)| format!("{}: {why}", p.display())).collect();
    let has = |needle: &str| reasons.iter().any(|r| r.contains(needle));
    assert!(has("empty: no frames"), "{reasons:?}");
    assert!(has("short: 1 frames, shorter than the window of 8"), "{reasons:?}");
    assert!(has("003.png: unreadable frame"), "{reasons:?}");
    assert!(has("40×40"), "{reasons:?}");
    // A malformed subjects.csv is an error with its line.
    std::fs::write(d.path().join("subjects.csv"), "clip_id,subject_id\na,1\nbroken line\n").unwrap();
    let e = load(d.path(), None, 8).unwrap_err().to_string();
    assert!(e.contains("subjects.csv:3"), "{e}");
    assert!(matches!(load(&d.path().join("nope"), None, 8), Err(DataError::Io { .. })));
}

#[test]
fn subject_folds_never_share_a_subject_and_stratified_folds_cover_every_class() {
    let d = tempfile::tempdir().unwrap();
    make_set(d.path(), 5, 2);
    let ds = load(d.path(), None, 2).unwrap();
    let subjects: Vec<Option<String>> = ds.clips.iter().map(|c| c.subject.clone()).collect();
    let folds = split::by_subject(&subjects, 5, 1).unwrap();
    let mut tested = HashSet::new();
    for f in &folds {
        let train: HashSet<_> = f.train.iter().map(|&i| subjects[i].clone()).collect();
        let test: HashSet<_> = f.test.iter().map(|&i| subjects[i].clone()).collect();
        assert!(train.is_disjoint(&test));
        assert_eq!(f.train.len() + f.test.len(), ds.clips.len());
        tested.extend(f.test.iter().copied());
    }
    assert_eq!(tested.len(), ds.clips.len(), "every clip is tested exactly once");
    let labels: Vec<usize> = ds.clips.iter().map(|c| c.class).collect();
    for f in split::stratified(&labels, 5, 1).unwrap() {
        let classes: HashSet<_> = f.test.iter().map(|&i| labels[i]).collect();
        assert_eq!(classes.len(), 11, "each fold tests every class");
    }
    assert!(split::by_subject(&subjects, 6, 1).is_err(), "5 subjects cannot make 6 folds");
}
