//! `gen` determinism and layout.

use facepilot_data::generate::{GenConfig, contact_sheet, generate};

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
            camouflage: 0.0,
            classes: None,
            brow_lift: 0.0,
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

#[test]
fn a_class_subset_holds_the_same_clips_as_the_full_set_and_a_wrong_name_is_an_error() {
    let (full, some) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let config = |out: &std::path::Path, classes: Option<Vec<String>>| GenConfig {
        out: out.to_path_buf(),
        subjects: 2,
        first_subject: 40,
        clips_per_class: 1,
        frames: 3,
        size: 32,
        seed: 5,
        beards: None,
        camouflage: 0.0,
        classes,
        brow_lift: 0.0,
    };
    generate(&config(full.path(), None), |_, _| {}).unwrap();
    let wanted = Some(vec!["wink".to_string(), "neutral".to_string()]);
    assert_eq!(generate(&config(some.path(), wanted), |_, _| {}).unwrap(), 4);
    let (a, b) = (files(full.path()), files(some.path()));
    let pngs: Vec<_> = b.iter().filter(|(p, _)| p.ends_with(".png")).collect();
    assert_eq!(pngs.len(), 2 * 2 * 3);
    for f in pngs {
        assert!(f.0.starts_with("neutral/") || f.0.starts_with("wink/"), "{}", f.0);
        assert!(a.contains(f), "{} differs from the full set's", f.0);
    }
    let bad = tempfile::tempdir().unwrap();
    let e = generate(&config(bad.path(), Some(vec!["grin".into()])), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("\"grin\" is not a class") && e.contains("neutral"), "{e}");
}

#[test]
fn the_contact_sheet_follows_the_beard_chance() {
    let size = 48;
    let (bare, bearded) =
        (contact_sheet(10, 1, 4, 16, size, Some(0.0), 0.0), contact_sheet(10, 1, 4, 16, size, Some(1.0), 0.0));
    let usual = contact_sheet(10, 1, 4, 16, size, None, 0.0);
    assert_eq!(bare.dimensions(), (4 * size as u32, 11 * size as u32));
    let row = |img: &image::RgbImage, r: u32| -> Vec<u8> {
        (r * size as u32..(r + 1) * size as u32)
            .flat_map(|y| (0..img.width()).flat_map(move |x| img.get_pixel(x, y).0))
            .collect()
    };
    for r in 0..11 {
        // Every row's face is bare in one and bearded in the other; the usual chance matches one.
        assert_ne!(row(&bare, r), row(&bearded, r), "row {r}");
        assert!(row(&usual, r) == row(&bare, r) || row(&usual, r) == row(&bearded, r), "row {r}");
    }
}
