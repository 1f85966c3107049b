//! `gen` determinism and layout.

use facepilot_data::generate::{GenConfig, generate};

fn files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    for (d, seed) in dirs.iter().zip([7, 7, 8]) {
        let c = GenConfig {
            out: d.path().to_path_buf(),
            subjects: 2,
            first_subject: 0,
            clips_per_class: 1,
            frames: 4,
            size: 32,
            seed,
            beards: None,
        };
        assert_eq!(generate(&c, |_, _| {}).unwrap(), 22);
    }
    let (a, b, c) = (files(dirs[0].path()), files(dirs[1].path()), files(dirs[2].path()));
    assert_eq!(a.len(), 11 * 2 * 4 + 2);
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(a.iter().any(|(p, _)| p == "subjects.csv"));
    assert!(a.iter().any(|(p, _)| p.starts_with("blink_left/s0001_blink_left_000/003.png")));
}
