//! A model's `exposure` range in `eval`: a dark data folder read through it scores as the same
//! folder brightened beforehand, read by the model without it.

use std::path::{Path, PathBuf};

mod common;

/// A drawn data folder (one subject, two classes, two clips each) at the model's 80 px.
fn small_gen(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    let args = ["gen", "--out", data.to_str().unwrap(), "--subjects", "1", "--clips-per-class", "2", "--frames", "16"];
    let (ok, _, err) = common::run(&[&args[..], &["--size", "80", "--classes", "smile,mouth_open", "-q"]].concat());
    assert!(ok, "{err}");
    data
}

/// Every PNG under `dir` rewritten as `edit` changes its RGB bytes.
fn rewrite_frames(dir: &Path, edit: &dyn Fn(&mut [u8], usize)) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rewrite_frames(&p, edit);
        } else if p.extension().is_some_and(|x| x == "png") {
            let mut img = image::open(&p).unwrap().to_rgb8();
            let side = img.width() as usize;
            edit(&mut img, side);
            img.save(&p).unwrap();
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let q = to.join(p.file_name().unwrap());
        if p.is_dir() { copy_dir(&p, &q) } else { std::fs::copy(&p, &q).map(|_| ()).unwrap() }
    }
}

/// The shipped RGB network alone, its config's `exposure` set (or not).
fn model(dir: &Path, exposure: Option<[f32; 2]>) -> PathBuf {
    let m = dir.join(format!("model_{}", exposure.is_some()));
    std::fs::create_dir_all(&m).unwrap();
    for f in ["model.safetensors", "config.json"] {
        std::fs::copy(common::model_dir().join(f), m.join(f)).unwrap();
    }
    let path = m.join("config.json");
    let mut c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let c = c.as_object_mut().unwrap();
    c.retain(|k, _| !k.starts_with("partner"));
    c.insert("exposure".into(), serde_json::json!(exposure));
    std::fs::write(&path, serde_json::Value::Object(c.clone()).to_string()).unwrap();
    m
}

/// `eval`'s per-clip scores.
fn scores(model: &Path, data: &Path, out: &Path) -> String {
    let (ok, _, err) = common::run(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--scores",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(ok, "{err}");
    std::fs::read_to_string(out).unwrap()
}

#[test]
fn a_dark_folder_read_through_an_exposure_range_scores_as_the_folder_brightened() {
    let dir = tempfile::tempdir().unwrap();
    let dark = small_gen(dir.path());
    rewrite_frames(&dark, &|rgb, _| rgb.iter_mut().for_each(|v| *v = (*v as f32 * 0.4) as u8));
    let brightened = dir.path().join("brightened");
    copy_dir(&dark, &brightened);
    let range = [0.7, 0.85];
    rewrite_frames(&brightened, &|rgb, side| {
        assert!(facepilot_gestures::expose(rgb, side, range) > 1.5, "a face at 0.4 of its light is brightened");
    });
    let (with, without) = (model(dir.path(), Some(range)), model(dir.path(), None));
    let through = scores(&with, &dark, &dir.path().join("a.csv"));
    assert_eq!(through, scores(&without, &brightened, &dir.path().join("b.csv")));
    assert_ne!(through, scores(&without, &dark, &dir.path().join("c.csv")), "the range changed nothing");

    // A bad range is named.
    let bad = model(&dir.path().join("bad"), Some([0.9, 0.5]));
    let (ok, _, err) = common::run(&["eval", "--model", bad.to_str().unwrap(), "--data", dark.to_str().unwrap(), "-q"]);
    assert!(!ok && err.contains("exposure"), "{err}");
}
