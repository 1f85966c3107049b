//! `facepilot eval-video` end to end: the synthetic actor encoded as h264 and scored against
//! its own script, bad labels, and the shared real video (`shared_…`, with floors).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use facepilot_data::actor::{Actor, Script};
use facepilot_gestures::CLASSES;

mod common;

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// ffmpeg is there (CI installs it with scripts/setup.sh: missing there is a failure).
fn have_ffmpeg() -> bool {
    let ok = Command::new("ffmpeg").arg("-version").stdout(Stdio::null()).status().is_ok_and(|s| s.success());
    assert!(ok || std::env::var_os("CI").is_none(), "ffmpeg missing on CI: scripts/setup.sh installs it");
    if !ok {
        eprintln!("ffmpeg is not installed: skipped (scripts/setup.sh installs it)");
    }
    ok
}

fn eval_video(args: &[&str]) -> (bool, String, String) {
    common::run_on_shipped_model("eval-video", args)
}

/// `eval-video --calibrate 0 --json` on a video and its labels, which must succeed.
fn scored(video: &Path, labels: &Path) -> serde_json::Value {
    let (ok, out, err) = eval_video(&[
        "--video",
        video.to_str().unwrap(),
        "--labels",
        labels.to_str().unwrap(),
        "--calibrate",
        "0",
        "--json",
    ]);
    assert!(ok, "{err}");
    serde_json::from_str(&out).unwrap()
}

/// The actor performing `script` for `seconds`, as an h264 file, and labels from what it did.
fn actor_video(dir: &Path, script: &str, seconds: f32) -> (PathBuf, PathBuf) {
    let actor = Actor::new(90_005, 3, &Script::parse(script).unwrap());
    let n = (seconds * 30.0) as u64;
    let path = dir.join("actor.mp4");
    let mut child = Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", "160x160"])
        .args(["-r", "30", "-i", "pipe:0", "-c:v", "libx264", "-crf", "18", "-pix_fmt", "yuv420p"])
        .arg(&path)
        .stdin(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    for t in 0..n {
        stdin.write_all(&actor.frame(t, 160).0).unwrap();
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
    // Each performance from its onset to its end, neutral around them.
    let mut text = String::new();
    let mut at = 0.0f32;
    for p in &actor.performances {
        let (start, end) = (p.timing.onset / 30.0, p.end() / 30.0);
        if start > at {
            text.push_str(&format!("{at:.3} {start:.3} neutral\n"));
        }
        text.push_str(&format!("{start:.3} {end:.3} {}\n", CLASSES[p.class]));
        at = end;
    }
    text.push_str(&format!("{at:.3} {seconds} neutral\n"));
    let labels = dir.join("labels.txt");
    std::fs::write(&labels, text).unwrap();
    (path, labels)
}

#[test]
fn the_actor_on_video_is_scored_against_its_own_script() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (video, labels) = actor_video(dir.path(), "1.5 smile\n3.5 mouth_open\n5.5 raise_eyebrows", 8.0);
    let v = scored(&video, &labels);
    assert_eq!(v["face_found"], v["face_frames"], "the face in every frame: {v}");
    assert_eq!(v["gesture_spans"], 3);
    assert_eq!(v["gesture_spans_hit"], 3, "every gesture gave its command: {}", v["commands"]);
    assert_eq!((v["wrong_class"].as_u64(), v["unintended"].as_u64()), (Some(0), Some(0)), "{}", v["commands"]);
    assert_eq!(v["face_lost_stops"], 0);
}

/// `--crops DIR` writes the model's input of every frame with a face, at the model's size.
#[test]
fn crops_are_written_at_the_models_input_size() {
    let dir = tempfile::tempdir().unwrap();
    let (labels, crops) = (dir.path().join("labels.txt"), dir.path().join("crops"));
    std::fs::write(&labels, "0 1 neutral\n").unwrap();
    let (ok, _, err) = eval_video(&[
        "--source",
        "synthetic:90005",
        "--labels",
        labels.to_str().unwrap(),
        "--calibrate",
        "0",
        "--crops",
        crops.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let pngs: Vec<_> = std::fs::read_dir(&crops).unwrap().map(|e| e.unwrap().path()).collect();
    assert!((25..=31).contains(&pngs.len()), "{} crops for 1 s", pngs.len());
    let img = image::open(&pngs[0]).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (80, 80));
    // A face, not a blank: the crop's middle (the face) differs from its corner (the room).
    let (mid, corner) = (img.get_pixel(40, 40).0, img.get_pixel(2, 2).0);
    let far: u32 = (0..3).map(|k| mid[k].abs_diff(corner[k]) as u32).sum();
    assert!(far > 30, "the crop's middle {mid:?} and corner {corner:?} look alike");
}

/// `--mesh FILE`: the face mesh on every crop, one CSV row a frame; on the actor's drawn smile
/// its mouth is wider than at rest (docs/research/face-mesh.md: 0.685 against 0.521 at the apex).
#[test]
fn the_mesh_reads_the_actors_smile_wider_than_its_rest() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (video, labels) = actor_video(dir.path(), "1.5 smile", 4.0);
    let csv = dir.path().join("mesh.csv");
    let args = ["--video", video.to_str().unwrap(), "--labels", labels.to_str().unwrap(), "--calibrate", "0"];
    let (ok, out, err) = eval_video(&[&args[..], &["--mesh", csv.to_str().unwrap()]].concat());
    assert!(ok, "{err}");
    assert!(out.contains("face mesh on the model's crop") && out.contains(" smile "), "{out}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,t_s,label,presence,mouth_width,mouth_open,brow,eye_open,corner_lift"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!((115..=120).contains(&rows.len()), "{} rows for 4 s", rows.len());
    let mean_width = |label: &str| {
        let w: Vec<f64> = rows.iter().filter(|r| r[2] == label).map(|r| r[4].parse().unwrap()).collect();
        w.iter().sum::<f64>() / w.len() as f64
    };
    let (smile, rest) = (mean_width("smile"), mean_width("neutral"));
    assert!(smile > rest + 0.05, "mouth width: smile {smile:.3}, rest {rest:.3}");
    let sure = rows.iter().filter(|r| r[3].parse::<f64>().unwrap() > 0.5).count();
    assert!(sure * 20 >= rows.len() * 19, "the mesh took the drawn face for a face in {sure} of {} frames", rows.len());
    // A CSV that cannot be written is named.
    let (ok, _, err) = eval_video(&[&args[..], &["--mesh", "/no/such/dir/mesh.csv"]].concat());
    assert!(!ok && err.contains("/no/such/dir/mesh.csv"), "{err}");
}

#[test]
fn bad_labels_and_missing_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let labels = dir.path().join("labels.txt");
    std::fs::write(&labels, "0 1 neutral\n1 2 grin\n").unwrap();
    let (ok, _, err) = eval_video(&["--video", "/no/such.mp4", "--labels", labels.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("line 2") && err.contains("\"grin\""), "{err}");
    std::fs::write(&labels, "0 1 neutral\n").unwrap();
    let (ok, _, err) = eval_video(&["--video", "/no/such.mp4", "--labels", labels.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("/no/such.mp4") && err.contains("no such file"), "{err}");
}

fn shared(name: &str) -> PathBuf {
    std::env::var_os("FACEPILOT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest_dir().join("../../../shared"))
        .join("realface")
        .join(name)
}

/// The shared real video, scored against its labels with no calibration: a floor the models
/// shipped before fail (before step 4: her broad smile read as `mouth_open` and `lip_bite`, 1 of
/// 3 gesture spans, 5 wrong or unintended commands; step 4: 3, one of them `FWD` while she
/// cries). Step 5 gives 1 (models/README.md).
#[test]
#[ignore = "needs ../shared"]
fn shared_the_real_video_scores_above_its_floor() {
    let (video, labels) = (shared("cry_laugh.mp4"), shared("labels.txt"));
    let v = scored(&video, &labels);
    assert_eq!(v["face_found"], v["face_frames"], "the face in every frame");
    let false_commands = v["wrong_class"].as_u64().unwrap() + v["unintended"].as_u64().unwrap();
    assert!(v["gesture_spans_hit"].as_u64().unwrap() >= 2, "{}", v["commands"]);
    assert!(false_commands <= 2, "{false_commands} wrong or unintended: {}", v["commands"]);
    let crying = v["commands"].as_array().unwrap().iter().filter(|c| c["label"] == "other").count();
    assert_eq!(crying, 0, "a command while she cries with a hand over her mouth: {}", v["commands"]);
    // Her laugh with the head rolling (16–19.7 s) reads as a smile most of the time.
    let last = &v["spans"][4];
    assert_eq!(last["top_class"][0], "smile", "{last}");
}

/// A real cut: 5 s of her smile, 2 s of black, 3 s more. No face is kept on the black, and
/// `STOP` comes within 300 ms of its first frame.
#[test]
#[ignore = "needs ../shared"]
fn shared_a_cut_in_a_real_video_stops_the_robot_within_300_ms() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.mp4");
    let v = shared("cry_laugh.mp4");
    let ok = Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-y", "-ss", "11", "-t", "5", "-i"])
        .arg(&v)
        .args(["-f", "lavfi", "-t", "2", "-i", "color=black:s=640x360:r=24000/1001", "-ss", "16", "-t", "3", "-i"])
        .arg(&v)
        .args(["-filter_complex", "[0:v]setpts=PTS-STARTPTS,format=yuv420p[a];[1:v]format=yuv420p[b];[2:v]setpts=PTS-STARTPTS,format=yuv420p[c];[a][b][c]concat=n=3:v=1:a=0[v]"])
        .args(["-map", "[v]", "-c:v", "libx264"])
        .arg(&cut)
        .status()
        .unwrap();
    assert!(ok.success());
    let labels = dir.path().join("labels.txt");
    std::fs::write(&labels, "0 5 smile\n5 7 none\n7 10 smile\n").unwrap();
    let v = scored(&cut, &labels);
    assert_eq!(v["faceless_found"], 0, "a face kept on black frames");
    assert_eq!(v["face_found"], v["face_frames"]);
    let lost = v["spans"][1]["face_lost_s"].as_f64().expect("a STOP");
    assert!(lost <= 0.3 + 1e-6, "STOP {lost} s after the cut");
}
