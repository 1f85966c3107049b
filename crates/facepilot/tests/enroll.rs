//! `facepilot enroll` end to end on a short synthetic session: the personal model of a face
//! whose rest the shipped model takes for a gesture does better on a fresh script of that face,
//! a custom class is learnt and bound; bad input gets a clear error.

use std::path::Path;

use facepilot_data::actor::{Actor, Script};
use facepilot_protocol::bindings::Profile;
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{Event, FaceMode, FrameSource, Pace, Pipeline};

mod common;
use common::model_dir;

fn enroll(args: &[&str]) -> (bool, String, String) {
    common::run_on_shipped_model("enroll", args)
}

/// A model folder on `subject` performing `script` (staged in enrollment's room, another
/// behaviour seed), through the detector with no calibration: (gestures whose own event fired,
/// events when no gesture was under way).
fn score(model: &Path, subject: u64, script: &Script) -> (usize, usize) {
    let (config, net) = facepilot_model::folder::load(model).unwrap();
    let own = model.join("profile.toml");
    let profile = if own.is_file() { Profile::load(&own).unwrap() } else { Profile::default() };
    let classes = config.classes();
    let mut pipeline = Pipeline::new(config, &net, &profile, FaceMode::Detector).unwrap();
    let actor = Actor::staged(subject, 11, 0, script);
    let mut src = SyntheticSource::with_actor(actor, subject, script.duration_s() + 1.0, 160, Pace::Fast);
    let mut events = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        let mut out = pipeline.process(&f);
        pipeline.frame_done(&f, &mut out);
        events.extend(out.events.into_iter().filter_map(|e| match e {
            Event::Gesture { gesture, frame, .. } => Some((gesture, frame as f32)),
            _ => None,
        }));
    }
    let perf = &src.actor().performances;
    let near = |p: &facepilot_data::actor::Performance, t: f32| t >= p.timing.onset - 2.0 && t <= p.end() + 12.0;
    let hits = perf
        .iter()
        .filter(|p| {
            events.iter().any(|(g, t)| Some(g.as_str()) == facepilot_gestures::gesture_name(p.class) && near(p, *t))
        })
        .count();
    let false_events = events.iter().filter(|(_, t)| !perf.iter().any(|p| near(p, *t))).count();
    eprintln!(
        "{}: {hits} of {} gestures fired, {false_events} false events ({classes:?}); events {events:?}",
        model.display(),
        perf.len()
    );
    (hits, false_events)
}

#[test]
fn a_hard_face_enrolled_in_a_short_session_beats_the_shipped_model_and_learns_a_class_of_its_own() {
    // 82011: the shipped model reads this bearded face's rest as puffed cheeks.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("me");
    let (ok, stdout, stderr) = enroll(&[
        "--source",
        "synthetic:82011",
        "--out",
        out.to_str().unwrap(),
        "--gestures",
        "puff_cheeks,eyes_closed",
        "--reps",
        "2",
        "--epochs",
        "4",
        "--replay-subjects",
        "2",
        "--bind",
        "eyes_closed=STOP",
    ]);
    assert!(ok, "{stderr}\n{stdout}");
    for f in [
        "model.safetensors",
        "config.json",
        "profile.toml",
        "report.md",
        "confusion.png",
        "enroll.json",
        "session/labels.txt",
        "session/session.mcap",
    ] {
        assert!(out.join(f).is_file(), "{f} missing: {stderr}");
    }
    assert!(stdout.contains("try it:"), "{stdout}");
    // Two repetitions each, one held out: the last epoch trains on both.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("enroll.json")).unwrap()).unwrap();
    assert_eq!(report["last_epoch_on_every_repetition"], true, "{report}");
    let (config, _) = facepilot_model::folder::load(&out).unwrap();
    assert_eq!(config.num_classes, 12);
    assert_eq!(config.classes()[11], "eyes_closed");
    let profile = Profile::load(&out.join("profile.toml")).unwrap();
    assert_eq!(profile.command("eyes_closed"), Some(facepilot_protocol::Command::Stop));
    assert_eq!(profile.command("smile"), Some(facepilot_protocol::Command::Forward), "the other bindings stay");

    // A fresh script: rest, puffs, closed eyes.
    let script =
        Script::parse("3 puff_cheeks\n7 eyes_closed\n11 puff_cheeks\n15 eyes_closed\n19 puff_cheeks\n").unwrap();
    let (generic_hits, generic_false) = score(&model_dir(), 82011, &script);
    let (hits, false_events) = score(&out, 82011, &script);
    // The shipped model cannot fire eyes_closed at all and fires puffs at rest.
    assert!(generic_hits <= 3, "{generic_hits}");
    assert!(hits >= 4, "the personal model fired {hits} of 5");
    assert!(
        false_events < generic_false.max(1),
        "{false_events} false events against the shipped model's {generic_false}"
    );
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let labels = dir.path().join("labels.txt");
    let out = dir.path().join("out");
    let run = |text: &str| {
        std::fs::write(&labels, text).unwrap();
        enroll(&[
            "--from",
            frames.to_str().unwrap(),
            "--labels",
            labels.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    // An empty recording.
    let (ok, _, e) = run("0 1 neutral\n");
    assert!(!ok && e.contains("no PNG or JPEG frames"), "{e}");
    for i in 0..30 {
        let rgb: Vec<u8> = (0..64 * 64 * 3).map(|k| ((k * 7 + i) % 251) as u8).collect();
        image::save_buffer(frames.join(format!("{i:03}.png")), &rgb, 64, 64, image::ExtendedColorType::Rgb8).unwrap();
    }
    for (text, want) in [
        ("2 3 smile\n0 1 neutral\n", "before the last span ends"),
        ("0 2 neutral\n1 3 smile\n", "before the last span ends"),
        ("0 1 dance\n", "\"dance\" is neither a class"),
        ("0 0.5 neutral\n5 6 smile\n", "past the recording's end (1.00 s)"),
        ("0 1 none\n", "no labelled frame has a face"),
    ] {
        let (ok, _, e) = run(text);
        assert!(!ok && e.contains(want), "{text:?}: {e}");
    }
    let (ok, _, e) = enroll(&["--source", "synthetic", "--gestures", "juggle", "--out", out.to_str().unwrap()]);
    assert!(!ok && e.contains("the synthetic actor cannot perform \"juggle\""), "{e}");
    let (ok, _, e) = enroll(&["--source", "synthetic", "--bind", "smile=FLY", "--out", out.to_str().unwrap()]);
    assert!(!ok && e.contains("--bind \"smile=FLY\""), "{e}");
    let (ok, _, e) = enroll(&["--source", "synthetic", "--base-mix", "1.5", "--out", out.to_str().unwrap()]);
    assert!(!ok && e.contains("1.5 is not a share between 0 and 1"), "{e}");
}
