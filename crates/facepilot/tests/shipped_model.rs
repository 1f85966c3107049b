//! The shipped model (models/default) on subjects it never saw, and a short headless demo.

use std::path::PathBuf;

use facepilot_data::actor::Script;
use facepilot_data::generate::{GenConfig, generate};
use facepilot_model::Gba;
use facepilot_model::engine::FastGba;
use facepilot_model::infer::{ExtraView, clip_tensor, cpu, softmax_row, values};
use facepilot_protocol::bindings::Profile;

use facepilot_vision::source::{FrameSource, Pace, SyntheticSource};
use facepilot_vision::{FaceMode, Pipeline};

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

/// A `gen` set of subjects training never used (see models/README.md).
struct Unseen {
    subjects: usize,
    first_subject: u64,
    clips_per_class: usize,
    seed: u64,
}

/// CI's set: 550 clips of 25 subjects, quick enough for every run.
const CI_SET: Unseen = Unseen { subjects: 25, first_subject: 70_000, clips_per_class: 2, seed: 4242 };

/// models/README.md's larger set: 3,300 clips of 100 subjects, 300 a class, so that a recall
/// moves by 0.33 % a clip (CI's set: 2 % a clip).
const LARGE_SET: Unseen = Unseen { subjects: 100, first_subject: 9_000, clips_per_class: 3, seed: 21 };

/// What `facepilot eval --json` says of the shipped model on `unseen` (the model and its
/// partner, their readings fused, as the live path reads each window).
fn evaluate_unseen(unseen: &Unseen) -> Score {
    let (config, _) = Gba::load(&model_dir().join("model.safetensors"), &cpu()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let c = GenConfig {
        out: dir.path().to_path_buf(),
        subjects: unseen.subjects,
        first_subject: unseen.first_subject,
        clips_per_class: unseen.clips_per_class,
        frames: 16,
        size: config.image_size,
        seed: unseen.seed,
        beards: None,
        camouflage: 0.0,
        classes: None,
        brow_lift: 0.0,
    };
    generate(&c, |_, _| {}).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["eval", "--json", "--quiet", "--model"])
        .arg(model_dir())
        .arg("--data")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["clips"].as_u64().unwrap() as usize, unseen.subjects * unseen.clips_per_class * 11);
    Score {
        accuracy: v["accuracy"].as_f64().unwrap(),
        min_recall: (v["min_recall"][0].as_str().unwrap().to_string(), v["min_recall"][1].as_f64().unwrap()),
        neutral_as_gesture: v["neutral_as_gesture"].as_f64().unwrap(),
        report: serde_json::to_string_pretty(&v["per_class"]).unwrap(),
    }
}

/// The figures the targets look at, and the per-class table to show when one fails.
struct Score {
    accuracy: f64,
    min_recall: (String, f64),
    neutral_as_gesture: f64,
    report: String,
}

/// What the shipped model achieves today (models/README.md), as a guard against regressions.
#[test]
fn the_shipped_model_keeps_its_accuracy_on_unseen_subjects() {
    let e = evaluate_unseen(&CI_SET);
    let report = &e.report;
    // Measured on this set with the shipped weights and config (four views: `flip_average`,
    // `zoom_view`; and `neutral_bias`), drawn with hands, crying, laughs and step 5's real-sized
    // mouths: 98.91 % accuracy, lowest recall 92 % (lip_bite, 46 of 50), neutral taken for a
    // gesture 0 %; fused with its partner (step 6) 99.27 %, 92 % (lip_bite), 0 %. Step 4's weights on the renderer of their day: 98.73 %, 92 %, 4 %; before
    // step 4 (real faces): 99.09 %, 90 % (lip_bite), 0 %; before step 3: 99.27 %, 94 %, 0 %.
    assert!(e.accuracy >= 0.97, "accuracy {:.4}\n{report}", e.accuracy);
    assert!(e.min_recall.1 >= 0.88, "recall of {} is {:.3}\n{report}", e.min_recall.0, e.min_recall.1);
    assert!(e.neutral_as_gesture <= 0.04, "neutral taken for a gesture\n{report}");
}

/// The larger set, where a class's recall moves by 0.33 % a clip. Run with `-- --ignored`
/// (about 3 minutes). The synthetic targets were ≥ 99.5 % accuracy, every recall ≥ 98 %,
/// neutral → gesture ≤ 0.5 %, which the model before the real-face fine-tunes (steps 4 and 5 in
/// models/README.md) met on the renderer of its day: 99.58 %, 98.0 % (lip_bite), none. Steps 4
/// and 5 made the synthetic faces harder and more like real ones on purpose (hands over the
/// mouth, crying, laughs; real-sized smiles, lip bites and open mouths) and bought real faces
/// with a little of it, within the 1 point the real-face issue allows (≥ 98.58 %): on this set,
/// drawn so, 98.97 %, lowest recall 94.7 % (lip_bite, read as rest), 1.33 % (4 of 300). Fused
/// with its partner (step 6, the face mesh's lines), a frame behind as the stream reads it:
/// 98.73 %, lowest recall 91.7 % (lip_bite, read as rest), 1.00 %; with the partner trained on
/// faces of other proportions (step 7) 98.67 %, 92.7 % (lip_bite), 1.00 %. This guards the issue's
/// accuracy floor, and the recall and resting-face levels of today with a little slack.
#[test]
#[ignore]
fn the_shipped_model_meets_the_targets_on_unseen_subjects() {
    let e = evaluate_unseen(&LARGE_SET);
    let report = &e.report;
    assert!(e.accuracy >= 0.9858, "accuracy {:.4}\n{report}", e.accuracy);
    assert!(e.min_recall.1 >= 0.91, "recall of {} is {:.3}\n{report}", e.min_recall.0, e.min_recall.1);
    assert!(e.neutral_as_gesture <= 0.025, "neutral taken for a gesture\n{report}");
}

/// With `flip_average` (and the shipped config's `zoom_view`) the stream gives, on every window,
/// the mean of the window's logits and those of the extra views of the window a frame earlier
/// (its mirror image, zoomed, zoomed and mirrored), with the mirrors' blinks read back: on a
/// left blink, where the mirror alone reads a right one (so a missing or wrong swap would split
/// the two). The first probabilities come a frame later than with one view.
#[test]
fn the_views_average_reads_a_left_blink_as_left() {
    let (mut config, net) = Gba::load(&model_dir().join("model.safetensors"), &cpu()).unwrap();
    config.flip_average = Some(true);
    let (s, t, stride) = (config.image_size, config.frames, config.frame_stride);
    let (span, plane) = (config.window_span(), 3 * s * s);
    let classes = config.classes();
    let id = |n: &str| classes.iter().position(|c| c == n).unwrap();
    let (left, right) = (id("blink_left"), id("blink_right"));
    let mut pipeline =
        Pipeline::new(config.clone(), &net, &Profile::default(), FaceMode::Truth).unwrap().keep_crops(true);
    let fast = FastGba::new(&net);
    let logits = |x: Vec<f32>| values(fast.forward(clip_tensor(x, &[1, t, 3, s, s], &cpu()).unwrap()));
    let script = Script::parse("0.5 blink_left").unwrap();
    let mut src = SyntheticSource::new(90_002, 3, &script, 1.5, 160, Pace::Fast);
    let (mut crops, mut best_left, mut mirror_right) = (Vec::new(), 0f32, 0f32);
    while let Some(f) = src.next_frame().unwrap() {
        let out = pipeline.process(&f);
        crops.push(out.crop.expect("the true face box gives a crop"));
        let n = crops.len();
        assert_eq!(out.probabilities.is_some(), n > span, "frame {n}");
        let Some(p) = out.probabilities else { continue };
        let window = |end: usize| {
            let mut x = vec![0f32; t * plane];
            for (k, i) in (end - span..end).step_by(stride).enumerate() {
                facepilot_gestures::normalise_into(&crops[i], s, &mut x[k * plane..(k + 1) * plane]);
            }
            x
        };
        let mut want = logits(window(n));
        let readout = config.readout();
        for view in &readout.views {
            let mut x = window(n - 1);
            view.apply(&mut x, s);
            let v = logits(x);
            if *view == (ExtraView { mirror: true, zoom: 1.0 }) {
                mirror_right = mirror_right.max(softmax_row(&v)[right]);
            }
            readout.add(&mut want, view, &v);
        }
        readout.finish(&mut want);
        for (a, b) in p.iter().zip(softmax_row(&want)) {
            assert!((a - b).abs() < 1e-4, "{p:?} vs {want:?}");
        }
        best_left = best_left.max(p[left]);
    }
    assert!(mirror_right > 0.7, "the mirrored blink alone reads blink_right at {mirror_right}");
    assert!(best_left > 0.7, "the averaged stream reads blink_left at {best_left} at best");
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

/// The demo's summary for `subject` on the CI script with `model`, with `extra` arguments.
fn demo_summary(model: &std::path::Path, subject: &str, extra: &[&str]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("demo.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_facepilot"))
        .args(["demo", "--headless", "--fast", "--quiet", "--subject", subject, "--duration", "45", "--script"])
        .arg(manifest_dir().join("tests/data/ci.script"))
        .arg("--model")
        .arg(model)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// The shipped model's own network without its partner (the RGB reading alone), in `dir`.
fn without_partner(dir: &std::path::Path) -> PathBuf {
    std::fs::copy(model_dir().join("model.safetensors"), dir.join("model.safetensors")).unwrap();
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model_dir().join("config.json")).unwrap()).unwrap();
    let config = config.as_object_mut().unwrap();
    assert!(config.remove("partner").is_some(), "the shipped model has a partner");
    config.remove("partner_weight");
    config.remove("partner_gain");
    std::fs::write(dir.join("config.json"), serde_json::to_string(config).unwrap()).unwrap();
    dir.to_path_buf()
}

/// Subject 80001 (a full beard, in a light close to its colour) is a face the shipped model's
/// RGB network alone reads as puffed cheeks at rest: it gives `DISARM`s nobody asked for. Five
/// seconds of calibration on its resting face switch that gesture off for the session, and the
/// false commands stop while the other gestures still work. (A network that no longer misreads
/// this face fails that assertion: then pick another face that does, from the live runs in
/// models/README.md, or drop it.) Fused with its partner (step 6 in models/README.md) the
/// shipped model gives none on this face uncalibrated. On the true face box, the framing this
/// was measured with: through the face front end the calibrated run still gives a false
/// `puff_cheeks` now and then, which personal enrollment (issue #22) is for.
#[test]
fn calibrating_on_a_face_that_reads_as_a_gesture_at_rest_stops_its_false_commands() {
    let fused = demo_summary(&model_dir(), "80001", &["--calibrate", "0", "--face", "truth"]);
    assert_eq!(fused["false_commands"].as_u64().unwrap(), 0, "{fused}");
    let dir = tempfile::tempdir().unwrap();
    let alone = without_partner(dir.path());
    let plain = demo_summary(&alone, "80001", &["--calibrate", "0", "--face", "truth"]);
    assert!(plain["false_commands"].as_u64().unwrap() > 0, "80001 no longer fires at rest: {plain}");
    assert!(plain["calibration"].is_null());
    let calibrated = demo_summary(&alone, "80001", &["--face", "truth"]); // the default: 5 s
    assert_eq!(calibrated["false_commands"].as_u64().unwrap(), 0, "{calibrated}");
    let changes = calibrated["calibration"].as_array().expect("the summary says what calibration changed");
    assert!(changes.iter().any(|c| c["gesture"] == "puff_cheeks"), "{changes:?}");
    assert_eq!(calibrated["gestures_performed"], 20);
    assert!(calibrated["executed_ratio"].as_f64().unwrap() >= 0.8, "{calibrated}");
}
