//! `facepilot mesh-input` on a `gen` folder, a luma-and-mesh model where it can and cannot be
//! read, and their errors.

use std::path::{Path, PathBuf};

mod common;

/// Every file under `dir`, relative to it, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Two classes of one drawn subject, 2 clips each of `frames` frames, at the model's 80 px.
fn small_gen(dir: &Path, frames: usize) -> PathBuf {
    let data = dir.join("data");
    let (ok, _, err) = common::run(&[
        "gen",
        "--out",
        data.to_str().unwrap(),
        "--subjects",
        "1",
        "--clips-per-class",
        "2",
        "--frames",
        &frames.to_string(),
        "--size",
        "80",
        "--classes",
        "smile,mouth_open",
        "-q",
    ]);
    assert!(ok, "{err}");
    data
}

/// The shipped model's folder copied with `"input"` set in its config.
fn model_with_input(dir: &Path, input: &str) -> PathBuf {
    let model = dir.join(format!("model_{input}"));
    std::fs::create_dir_all(&model).unwrap();
    for f in ["model.safetensors", "config.json"] {
        std::fs::copy(common::model_dir().join(f), model.join(f)).unwrap();
    }
    set_config(&model, "input", input.into());
    // The shipped network alone: its partner is not copied.
    edit_config(&model, |c| c.retain(|k, _| !k.starts_with("partner")));
    model
}

/// Sets one key of a model folder's config.
fn set_config(model: &Path, key: &str, value: serde_json::Value) {
    edit_config(model, |c| {
        c.insert(key.to_string(), value);
    });
}

/// Rewrites a model folder's config as `edit` changes it.
fn edit_config(model: &Path, edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) {
    let path = model.join("config.json");
    let mut config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(config.as_object_mut().unwrap());
    std::fs::write(&path, config.to_string()).unwrap();
}

/// Every frame is converted (the other files copied): the luminance in channel 0, and on most
/// drawn faces the mesh's lips in channel 1.
#[test]
fn mesh_input_converts_every_frame_of_a_gen_folder() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_gen(dir.path(), 4);
    let out = dir.path().join("mesh");
    let (ok, _, err) =
        common::run(&["mesh-input", "--data", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"]);
    assert!(ok, "{err}");
    let (from, to) = (files(&data), files(&out));
    assert_eq!(from.len(), to.len(), "{from:?} against {to:?}");
    let (mut frames, mut with_lips) = (0, 0);
    for rel in &from {
        if rel.extension().is_some_and(|e| e == "png") {
            let src = image::open(data.join(rel)).unwrap().to_rgb8();
            let dst = image::open(out.join(rel)).unwrap().to_rgb8();
            assert_eq!(src.dimensions(), dst.dimensions());
            for (a, b) in src.pixels().zip(dst.pixels()) {
                let luma = 0.299 * a[0] as f32 + 0.587 * a[1] as f32 + 0.114 * a[2] as f32;
                assert!((luma - b[0] as f32).abs() <= 1.0, "{rel:?}: luma {luma} written as {}", b[0]);
            }
            frames += 1;
            with_lips += dst.pixels().any(|p| p[1] > 128) as usize;
        } else {
            assert!(to.contains(rel), "{rel:?} not copied");
        }
    }
    assert_eq!(frames, 2 * 2 * 4);
    assert!(with_lips * 4 >= frames * 3, "lips drawn on {with_lips} of {frames} frames");
}

/// `--soften-luma 1` softens every clip's luminance and keeps the lines; with
/// `--soften-keep-eyes` a band across the eyes (upper half of the face) keeps its luminance.
#[test]
fn softening_keeps_the_lines_and_on_request_the_eyes() {
    let dir = tempfile::tempdir().unwrap();
    let data = small_gen(dir.path(), 2);
    let convert = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["mesh-input", "--data", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"];
        args.extend_from_slice(extra);
        let (ok, _, err) = common::run(&args);
        assert!(ok, "{err}");
        out
    };
    let plain = convert("plain", &[]);
    let soft = convert("soft", &["--soften-luma", "1"]);
    let eyes = convert("eyes", &["--soften-luma", "1", "--soften-keep-eyes"]);
    let mut frames = 0;
    for rel in files(&plain).iter().filter(|r| r.extension().is_some_and(|e| e == "png")) {
        let [p, s, e] = [&plain, &soft, &eyes].map(|d| image::open(d.join(rel)).unwrap().to_rgb8());
        let side = p.width() as usize;
        let (mut changed, mut kept, mut kept_low) = (0, 0, 0);
        for (i, ((a, b), c)) in p.pixels().zip(s.pixels()).zip(e.pixels()).enumerate() {
            assert_eq!((a[1], a[2]), (b[1], b[2]), "{rel:?}: softening moved the lines");
            assert_eq!((a[1], a[2]), (c[1], c[2]), "{rel:?}");
            changed += (a[0] != b[0]) as usize;
            if a[0] == c[0] && a[0] != b[0] {
                kept += 1;
                kept_low += (i / side > side * 3 / 5) as usize;
            }
        }
        let n = side * side;
        assert!(changed * 2 > n, "{rel:?}: only {changed} of {n} pixels softened");
        if p.pixels().any(|px| px[2] > 128) {
            // A face was found: its eyes' band kept, nothing of the mouth's rows.
            assert!(kept * 20 > n, "{rel:?}: only {kept} of {n} pixels kept sharp");
            assert!(kept_low * 50 < kept, "{rel:?}: {kept_low} of the {kept} kept pixels below the eyes");
        }
        frames += 1;
    }
    assert_eq!(frames, 2 * 2 * 2);
}

#[test]
fn mesh_input_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = common::run(&["mesh-input", "--data", "/no/such/data", "--out", "/tmp/x"]);
    assert!(!ok && err.contains("/no/such/data"), "{err}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = dir.path().join("out");
    let (ok, _, err) = common::run(&["mesh-input", "--data", empty.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!ok && err.contains("no PNG or JPEG frames"), "{err}");
    let inside = empty.join("mesh");
    let (ok, _, err) =
        common::run(&["mesh-input", "--data", empty.to_str().unwrap(), "--out", inside.to_str().unwrap()]);
    assert!(!ok && err.contains("inside --data"), "{err}");
    let (ok, _, err) = common::run(&[
        "mesh-input",
        "--data",
        empty.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--soften-luma",
        "2",
    ]);
    assert!(!ok && err.contains("--soften-luma"), "{err}");
}

/// The live path converts each crop for a luma-and-mesh model (the same weights read it
/// otherwise than RGB); an input it does not know is refused when the model loads; enrollment
/// and an RGB fine-tuning refuse such a model.
#[test]
fn a_luma_mesh_model_is_read_where_it_can_be_and_refused_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let model = model_with_input(dir.path(), "luma_mesh");
    let labels = dir.path().join("labels.txt");
    std::fs::write(&labels, "0 1 neutral\n").unwrap();
    let labels = labels.to_str().unwrap();
    let (rgb_trace, mesh_trace) = (dir.path().join("rgb.csv"), dir.path().join("mesh.csv"));
    let source = ["--source", "synthetic:90005", "--labels", labels, "--calibrate", "0", "--json", "--trace"];
    let (ok, _, err) =
        common::run_on_shipped_model("eval-video", &[&source[..], &[rgb_trace.to_str().unwrap()]].concat());
    assert!(ok, "{err}");
    let (ok, out, err) = common::run(
        &[&["eval-video", "--model", model.to_str().unwrap()], &source[..], &[mesh_trace.to_str().unwrap()]].concat(),
    );
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["face_found"], v["face_frames"], "{v}");
    let (rgb, mesh) = (std::fs::read_to_string(&rgb_trace).unwrap(), std::fs::read_to_string(&mesh_trace).unwrap());
    assert_eq!(rgb.lines().count(), mesh.lines().count());
    assert_ne!(rgb, mesh, "the same probabilities with and without the conversion");

    // `soften_luma` softens the live crops too (outside the eyes): other probabilities again.
    let soft = model_with_input(&dir.path().join("soft"), "luma_mesh");
    set_config(&soft, "soften_luma", 8.into());
    let soft_trace = dir.path().join("soft.csv");
    let (ok, _, err) = common::run(
        &[&["eval-video", "--model", soft.to_str().unwrap()], &source[..], &[soft_trace.to_str().unwrap()]].concat(),
    );
    assert!(ok, "{err}");
    let softened = std::fs::read_to_string(&soft_trace).unwrap();
    assert_eq!(softened.lines().count(), mesh.lines().count());
    assert_ne!(softened, mesh, "the same probabilities with and without softening");
    for (input, radius, says) in [(serde_json::Value::Null, 8, "only"), ("luma_mesh".into(), 0, "1–16")] {
        let m = model_with_input(&dir.path().join(format!("bad{radius}")), "luma_mesh");
        set_config(&m, "input", input);
        set_config(&m, "soften_luma", radius.into());
        let (ok, _, err) = common::run(&[
            "eval-video",
            "--model",
            m.to_str().unwrap(),
            "--source",
            "synthetic:90005",
            "--labels",
            labels,
        ]);
        assert!(!ok && err.contains("soften_luma") && err.contains(says), "{err}");
    }

    let bogus = model_with_input(dir.path(), "infrared");
    let (ok, _, err) = common::run(&[
        "eval-video",
        "--model",
        bogus.to_str().unwrap(),
        "--source",
        "synthetic:90005",
        "--labels",
        labels,
    ]);
    assert!(!ok && err.contains("infrared"), "{err}");

    let (ok, _, err) = common::run(&[
        "enroll",
        "--model",
        model.to_str().unwrap(),
        "--source",
        "synthetic:5",
        "--out",
        dir.path().join("me").to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("luminance-and-mesh"), "{err}");

    // Clips as long as the shipped model's window (8 frames, stride 2).
    let data = small_gen(dir.path(), 16);
    let (ok, _, err) = common::run(&[
        "train",
        "--data",
        data.to_str().unwrap(),
        "--out",
        dir.path().join("run").to_str().unwrap(),
        "--init-model",
        model.to_str().unwrap(),
        "--epochs",
        "1",
    ]);
    assert!(!ok && err.contains("--input luma-mesh"), "{err}");
}
