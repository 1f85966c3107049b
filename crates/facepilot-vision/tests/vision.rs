//! The detector on a real photograph, the sources' errors, recordings, and the streaming
//! recognizer against the batch network.

use facepilot_data::actor::Script;
use facepilot_data::recording::{FrameHeader, RecordingWriter};
use facepilot_model::engine::FastGba;
use facepilot_model::infer::{cpu, softmax_row, values};
use facepilot_model::{Gba, GbaConfig};
use facepilot_vision::replay::{self, ReplaySource};
use facepilot_vision::source::{self, FrameSource, SyntheticSource};
use facepilot_vision::stream::StreamingRecognizer;
use facepilot_vision::{Pace, SourceError, SourceOptions};

#[test]
fn the_synthetic_actor_keeps_a_neutral_face_for_the_rest_it_is_given() {
    // Frames at which the actor is under way with a gesture, with and without 3 s of rest first.
    let performing = |rest_s: f32| -> Vec<u64> {
        let o = SourceOptions { pace: Pace::Fast, seconds: 8.0, rest_s, size: 64, ..SourceOptions::default() };
        let mut s = source::open("synthetic", &o).unwrap();
        let mut at = Vec::new();
        while let Some(f) = s.next_frame().unwrap() {
            if f.truth.as_ref().is_some_and(|t| t.performing.is_some()) {
                at.push(f.index);
            }
        }
        at
    };
    let (plain, rested) = (performing(0.0), performing(3.0));
    assert!(plain.first().is_some_and(|&i| i < 60), "the random script starts after a second: {plain:?}");
    assert!(rested.first().is_some_and(|&i| i >= 90), "a gesture within the 3 s of rest: {rested:?}");
}

#[test]
fn sources_name_what_is_wrong() {
    let o = SourceOptions::default();
    let err = |spec: &str| source::open(spec, &o).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err("frames:/no/such/folder").contains("/no/such/folder"));
    assert!(err("webcam").contains("unknown source"));
    assert!(err("camera:0").starts_with("camera 0:"));
    assert!(err("replay:/no/such/file").contains("/no/such/file"));
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(err(&format!("frames:{}", empty.display())).contains("no PNG or JPEG"));
    assert!(err("video:/no/such/clip.mp4").contains("/no/such/clip.mp4: no such file"));
    // A folder with a good frame, then a broken one: the first plays, the second is an error.
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    image::RgbImage::from_pixel(32, 24, image::Rgb([10, 20, 30])).save(frames.join("000.png")).unwrap();
    image::RgbImage::from_pixel(32, 24, image::Rgb([10, 20, 30])).save(frames.join("001.png")).unwrap();
    std::fs::write(frames.join("002.png"), b"\x89PNG garbage").unwrap();
    let mut s = source::open(&format!("frames:{}", frames.display()), &SourceOptions { pace: Pace::Fast, ..o.clone() })
        .unwrap();
    let f = s.next_frame().unwrap().unwrap();
    assert_eq!((f.width, f.height, f.rgb[..3].to_vec()), (32, 24, vec![10, 20, 30]));
    // Unpaced, the folder's frames keep its 30 FPS clock, however fast they decode.
    let g = s.next_frame().unwrap().unwrap();
    assert_eq!(g.captured_at_us - f.captured_at_us, 33_333);
    match s.next_frame() {
        Err(SourceError::BadFrame { path, .. }) => assert!(path.ends_with("002.png")),
        other => panic!("expected a bad frame, got {other:?}"),
    }
    // The same folder taken at 20 FPS (`DIR@20`), at 30 FPS: files 0, 1 (at 33 ms, nearest
    // 50 ms), 1 again (67 ms), then the broken one (100 ms).
    let fast = SourceOptions { pace: Pace::Fast, ..o.clone() };
    let mut s = source::open(&format!("frames:{}@20", frames.display()), &fast).unwrap();
    assert!(s.describe().ends_with("at 20 FPS, resampled to 30"), "{}", s.describe());
    let f = s.next_frame().unwrap().unwrap();
    let g = s.next_frame().unwrap().unwrap();
    let h = s.next_frame().unwrap().unwrap();
    assert_eq!((g.index, h.index, h.captured_at_us - f.captured_at_us), (1, 2, 66_667));
    assert!(matches!(s.next_frame(), Err(SourceError::BadFrame { .. })));
    assert!(err(&format!("frames:{}@0", frames.display())).contains("@0"));
}

#[test]
fn an_old_recording_is_named_as_such_and_converts_to_mcap_with_the_same_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (dir.path().join("session.fprec"), dir.path().join("session.mcap"));
    let script = Script::parse("0.2 smile").unwrap();
    let mut src = SyntheticSource::new(90_000, 1, &script, 0.5, 64, Pace::Fast);
    let mut out = RecordingWriter::new(std::io::BufWriter::new(std::fs::File::create(&old).unwrap())).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        let t = f.truth.as_ref().unwrap();
        let h = FrameHeader {
            index: f.index,
            width: f.width,
            height: f.height,
            t_us: f.index * 33_333,
            face: Some([t.face.0, t.face.1, t.face.2]),
            performing: t.performing,
        };
        out.write(&h, &f.rgb).unwrap();
        frames.push(f);
    }
    out.flush().unwrap();
    drop(out);
    assert_eq!(frames.len(), 15);
    let e = ReplaySource::open(&old, Pace::Fast).err().unwrap().to_string();
    assert!(e.contains("old format") && e.contains("convert-replay"), "{e}");
    let stats = replay::convert(&old, &new, &[]).unwrap();
    assert_eq!(stats.frames, 15);
    let mut rep = ReplaySource::open(&new, Pace::Fast).unwrap();
    let mut last = 0;
    for f in &frames {
        let g = rep.next_frame().unwrap().unwrap();
        assert_eq!(
            (g.index, &g.rgb, g.truth.as_ref().map(|t| (t.face, t.performing))),
            (f.index, &f.rgb, f.truth.as_ref().map(|t| (t.face, t.performing)))
        );
        assert!(g.index == 0 || g.captured_at_us - last == 33_333, "the recorded spacing is kept");
        last = g.captured_at_us;
    }
    assert!(rep.next_frame().unwrap().is_none());
    std::fs::write(&new, b"hello\n").unwrap();
    assert!(ReplaySource::open(&new, Pace::Fast).err().unwrap().to_string().contains("not an MCAP recording"));
}

#[test]
fn a_hostile_recording_header_is_an_error_never_a_panic_or_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let (path, out) = (dir.path().join("bad.fprec"), dir.path().join("out.mcap"));
    let header = |h: &str| format!("facepilot-recording 1\n{h}\n").into_bytes();
    for (h, want) in [
        // Sizes whose product overflows, or too big to hold.
        (
            r#"{"index":0,"width":18446744073709551615,"height":3,"t_us":0,"face":null,"performing":null}"#,
            "impossible size",
        ),
        (r#"{"index":0,"width":100000,"height":100000,"t_us":0,"face":null,"performing":null}"#, "impossible size"),
        // A timestamp years ahead: not a sleep of years.
        (r#"{"index":0,"width":1,"height":1,"t_us":18446744073709551615,"face":null,"performing":null}"#, "jumps"),
    ] {
        std::fs::write(&path, header(h)).unwrap();
        let e = replay::convert(&path, &out, &[]).unwrap_err().to_string();
        assert!(e.contains(want), "{h}: {e}");
    }
    // A "header" of a megabyte with no newline is refused without reading it all.
    let mut big = b"facepilot-recording 1\n".to_vec();
    big.extend(std::iter::repeat_n(b'x', 1 << 20));
    std::fs::write(&path, big).unwrap();
    let e = replay::convert(&path, &out, &[]).unwrap_err().to_string();
    assert!(e.contains("header longer"), "{e}");
}

#[test]
fn a_frame_folder_plays_in_the_order_its_numbers_say() {
    let dir = tempfile::tempdir().unwrap();
    // 1.png … 12.png, unpadded, each a flat grey of its number: text order would put 10 before 2.
    for k in 1..=12u8 {
        image::RgbImage::from_pixel(8, 8, image::Rgb([k * 10, k * 10, k * 10]))
            .save(dir.path().join(format!("{k}.png")))
            .unwrap();
    }
    let o = SourceOptions { pace: Pace::Fast, ..SourceOptions::default() };
    let mut s = source::open(&format!("frames:{}", dir.path().display()), &o).unwrap();
    let mut greys = Vec::new();
    while let Some(f) = s.next_frame().unwrap() {
        greys.push(f.rgb[0] / 10);
    }
    assert_eq!(greys, (1..=12).collect::<Vec<u8>>());
}

#[test]
fn the_streaming_recognizer_matches_the_network_on_each_window() {
    let config = GbaConfig::new().with_width(0.5).with_image_size(48).with_frames(4).with_frame_stride(2);
    let net = Gba::new(&config, &cpu()).unwrap();
    let mut stream = StreamingRecognizer::new(config.clone(), &net);
    assert_eq!(stream.span(), 7);
    let script = Script::parse("0.1 mouth_open").unwrap();
    let mut src = SyntheticSource::new(90_002, 3, &script, 0.5, 48, Pace::Fast);
    let mut crops = Vec::new();
    let fast = FastGba::new(&net);
    while let Some(f) = src.next_frame().unwrap() {
        let probs = stream.push(&f.rgb);
        crops.push(f.rgb);
        let n = crops.len();
        assert_eq!(probs.is_some(), n >= 7);
        if let Some(p) = probs {
            // The batch network on the same window: frames n-7, n-5, n-3, n-1.
            let mut x = vec![0f32; 4 * 3 * 48 * 48];
            for (k, i) in (n - 7..n).step_by(2).enumerate() {
                facepilot_gestures::normalise_into(&crops[i], 48, &mut x[k * 3 * 48 * 48..(k + 1) * 3 * 48 * 48]);
            }
            let t = facepilot_model::infer::clip_tensor(x, &[1, 4, 3, 48, 48], &cpu()).unwrap();
            let want = softmax_row(&values(fast.forward(t)));
            for (a, b) in p.iter().zip(&want) {
                assert!((a - b).abs() < 1e-4, "{p:?} vs {want:?}");
            }
        }
    }
}

/// A real camera delivers frames. Needs a camera:
/// `cargo test --release -p facepilot-vision --features camera -- --ignored`.
#[cfg(feature = "camera")]
#[test]
#[ignore]
fn a_real_camera_gives_frames() {
    let mut cam = source::open("camera:0", &SourceOptions::default()).expect("no camera 0");
    for _ in 0..10 {
        let f = cam.next_frame().unwrap().unwrap();
        assert!(f.width >= 160 && f.height >= 120 && f.rgb.len() == f.width * f.height * 3);
    }
}
