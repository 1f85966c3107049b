//! `facepilot adapt` end to end: the faces it finds in a real photograph, what it writes and
//! changes, and its errors.

use std::path::{Path, PathBuf};

use facepilot_model::weights::{StoredTensor, TensorFile};

mod common;

fn adapt(args: &[&str]) -> (bool, String, String) {
    common::run_on_shipped_model("adapt", args)
}

fn shared(name: &str) -> PathBuf {
    std::env::var_os("FACEPILOT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
        .join("realface")
        .join(name)
}

fn floats(f: &TensorFile, name: &str) -> Vec<f32> {
    match &f.tensors[name] {
        StoredTensor::Float { values, .. } => values.clone(),
        StoredTensor::Int { .. } => panic!("{name} is not a float tensor"),
    }
}

/// A grey picture: a photograph with no face in it.
fn grey_png(path: &Path) {
    image::RgbImage::from_pixel(320, 240, image::Rgb([128, 128, 128])).save(path).unwrap();
}

#[test]
fn missing_inputs_and_faceless_pictures_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let (ok, _, err) = adapt(&["--real", "/no/such.jpg", "--out", out]);
    assert!(!ok && err.contains("/no/such.jpg"), "{err}");
    let (ok, _, err) = adapt(&["--real", "/no/such.mp4", "--out", out]);
    assert!(!ok && err.contains("/no/such.mp4"), "{err}");
    let (ok, _, err) = adapt(&["--real", "synthetic:5", "--out", out]);
    assert!(!ok && err.contains("does not end"), "{err}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let (ok, _, err) = adapt(&["--real", empty.to_str().unwrap(), "--out", out]);
    assert!(!ok && err.contains("no PNG or JPEG photographs"), "{err}");
    let grey = dir.path().join("grey.png");
    grey_png(&grey);
    let (ok, _, err) = adapt(&["--real", grey.to_str().unwrap(), "--out", out]);
    assert!(!ok && err.contains("no face found"), "{err}");
    let (ok, _, err) = adapt(&["--real", grey.to_str().unwrap(), "--real-share", "1.5", "--out", out]);
    assert!(!ok && err.contains("within 0–1"), "{err}");
    assert!(!Path::new(out).exists(), "a model written after an error");
}

/// The group photograph's five faces are each measured (the whole picture's view finds one,
/// its halves the rest); the model written differs from the shipped one in its BatchNorm
/// statistics only, and loads with its partner.
#[test]
#[ignore = "needs ../shared"]
fn shared_adapt_measures_every_face_of_the_group_photograph() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let group = shared("group_smiling.jpg");
    let (ok, _, err) = adapt(&[
        "--real",
        group.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--batches",
        "24",
        "--batch",
        "8",
        "--drawn",
        "40",
        "-q",
    ]);
    assert!(ok, "{err}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("adapt.json")).unwrap()).unwrap();
    assert_eq!(record["real"][0][1], 5, "{record}");
    let (config, _) = facepilot_model::folder::load(&out).expect("the adapted model loads");
    let partner = facepilot_model::folder::load_partner(&out, &config).expect("its partner goes along");
    assert!(partner.is_some(), "the shipped model's partner is named and copied");
    let shipped = TensorFile::read(&common::model_dir().join("model.safetensors")).unwrap();
    let adapted = TensorFile::read(&out.join("model.safetensors")).unwrap();
    let mut moved = 0;
    for (name, t) in &shipped.tensors {
        if let StoredTensor::Int { .. } = t {
            continue;
        }
        let same = floats(&shipped, name) == floats(&adapted, name);
        if name.contains("running_") {
            moved += usize::from(!same);
        } else {
            assert!(same, "{name} changed");
        }
    }
    assert!(moved > 100, "only {moved} statistics moved");
}
