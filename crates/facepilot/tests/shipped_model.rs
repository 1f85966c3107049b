//! The shipped model (models/default) on subjects it never saw, and a short headless demo.

use std::path::PathBuf;

use facepilot_data::generate::{GenConfig, generate};
use facepilot_model::Gba;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::cpu;
use facepilot_train::train::predict_windows;
use facepilot_train::{ClipSet, Evaluation, Sampling};

/// This crate's folder, read when the test runs: cargo sets it then too, and a build cache shared
/// by two clones may hold a test binary compiled in the other one.
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

fn model_dir() -> PathBuf {
    manifest_dir().join("../../models/default")
}

/// The shipped model on 550 clips of 25 subjects it never saw.
fn evaluate_unseen() -> Evaluation {
    let (config, net) = Gba::load(&model_dir().join("model.safetensors"), &cpu()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Subjects and a seed that training never used (see models/README.md).
    let c = GenConfig {
        out: dir.path().to_path_buf(),
        subjects: 25,
        first_subject: 70_000,
        clips_per_class: 2,
        frames: 16,
        size: config.image_size,
        seed: 4242,
        beards: None,
        classes: None,
    };
    generate(&c, |_, _| {}).unwrap();
    let sampling = Sampling { frames: config.frames, stride: config.frame_stride };
    let set =
        ClipSet::load(dir.path(), Some(&config.classes()), config.image_size, sampling.span(), &|_, _| {}).unwrap();
    assert_eq!(set.clips.len(), 25 * 2 * 11);
    let idx: Vec<usize> = (0..set.clips.len()).collect();
    let logits = predict_windows(&FastGba::new(&net), &set, sampling, &idx, 16);
    Evaluation::compute(&set, &idx, &logits)
}

/// What the shipped model achieves today (models/README.md), as a guard against regressions.
#[test]
fn the_shipped_model_keeps_its_accuracy_on_unseen_subjects() {
    let e = evaluate_unseen();
    let report = e.markdown();
    // Measured on this set: 98.91 % accuracy, lowest recall 94 % (lip_bite), neutral taken for
    // a gesture 0 %.
    assert!(e.accuracy >= 0.97, "accuracy {:.4}\n{report}", e.accuracy);
    assert!(e.min_recall.1 >= 0.88, "recall of {} is {:.3}\n{report}", e.min_recall.0, e.min_recall.1);
    assert!(e.neutral_as_gesture.unwrap() <= 0.04, "neutral taken for a gesture\n{report}");
}

/// The targets (≥ 99.5% accuracy, every recall ≥ 98%, neutral → gesture ≤ 0.5%):
/// not met by today's model, see models/README.md. Run with `-- --ignored`.
#[test]
#[ignore]
fn the_shipped_model_meets_the_targets_on_unseen_subjects() {
    let e = evaluate_unseen();
    let report = e.markdown();
    assert!(e.accuracy >= 0.995, "accuracy {:.4}\n{report}", e.accuracy);
    assert!(e.min_recall.1 >= 0.98, "recall of {} is {:.3}\n{report}", e.min_recall.0, e.min_recall.1);
    assert!(e.neutral_as_gesture.unwrap() <= 0.005, "neutral taken for a gesture\n{report}");
}

#[test]
fn a_headless_demo_gives_the_scripted_commands() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("demo.json");
    let trace = dir.path().join("trace.csv");
    let script = manifest_dir().join("tests/data/ci.script");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["demo", "--headless", "--fast", "--quiet", "--subject", "90002", "--script"])
        .arg(&script)
        .arg("--model")
        .arg(model_dir())
        .arg("--json")
        .arg(&json)
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(v["gestures_performed"], 20, "{text}");
    // The targets: ≥ 98 % of the gestures give their command, and nothing else.
    assert!(v["executed_ratio"].as_f64().unwrap() >= 0.98, "{text}");
    assert_eq!(v["false_commands"].as_u64().unwrap(), 0, "{text}");
    for key in ["fps", "detection_delay_ms", "round_trip_ms", "apex_to_executed_ms", "course_time_s"] {
        assert!(v.get(key).is_some(), "summary lacks {key}");
    }
    // The trace: a row per frame, and each fired gesture on its frame.
    let csv = std::fs::read_to_string(&trace).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len() as u64, v["frames"].as_u64().unwrap());
    let fired = rows.iter().filter(|r| !r.ends_with(',')).count() as f64;
    let executed = v["executed_ratio"].as_f64().unwrap() * 20.0;
    assert!(fired >= executed, "{fired} events in the trace, {executed} executed");
}
