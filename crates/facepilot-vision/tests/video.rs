//! `video:FILE` on files these tests make with ffmpeg (skipped, with a note, where ffmpeg is
//! missing: `scripts/setup.sh` installs it, and CI runs it), and on the shared real video.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use facepilot_data::actor::{Actor, Script};
use facepilot_vision::source::{self, SourceOptions};
use facepilot_vision::{FrameSource, Pace, SourceError};

fn have_ffmpeg() -> bool {
    let ok = Command::new("ffmpeg").arg("-version").stdout(Stdio::null()).status().is_ok_and(|s| s.success());
    if !ok {
        eprintln!("ffmpeg is not installed: skipped (scripts/setup.sh installs it)");
    }
    ok
}

/// Encodes raw RGB frames (`w × h`, at `fps`) with extra ffmpeg arguments into `out`.
fn encode(frames: &[Vec<u8>], w: usize, h: usize, fps: u32, args: &[&str], out: &Path) {
    let mut child = Command::new("ffmpeg")
        .args(["-nostdin", "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .args(["-s", &format!("{w}x{h}"), "-r", &fps.to_string(), "-i", "pipe:0"])
        .args(args)
        .arg(out)
        .stdin(Stdio::piped())
        .spawn()
        .expect("ffmpeg starts");
    let mut stdin = child.stdin.take().unwrap();
    for f in frames {
        stdin.write_all(f).unwrap();
    }
    drop(stdin);
    assert!(child.wait().unwrap().success(), "ffmpeg encoded {}", out.display());
}

/// Flat frames whose grey level says which frame they are (`index × 10 + 20`).
fn numbered(n: usize, w: usize, h: usize) -> Vec<Vec<u8>> {
    (0..n).map(|i| vec![(20 + 10 * i) as u8; w * h * 3]).collect()
}

/// Which numbered frame a decoded one is.
fn number_of(rgb: &[u8]) -> usize {
    let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len() as f64;
    ((mean - 20.0) / 10.0).round() as usize
}

fn open(path: &Path) -> Result<Box<dyn FrameSource>, SourceError> {
    let spec = format!("video:{}", path.display());
    source::open(&spec, &SourceOptions { pace: Pace::Fast, ..SourceOptions::default() })
}

fn all_frames(src: &mut dyn FrameSource) -> Vec<facepilot_vision::Frame> {
    let mut out = Vec::new();
    while let Some(f) = src.next_frame().expect("a frame or the end") {
        out.push(f);
        assert!(out.len() < 10_000, "the stream ends");
    }
    out
}

#[test]
fn the_synthetic_actor_as_h264_plays_back_frame_for_frame() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let actor = Actor::new(90_000, 7, &Script::parse("0.3 smile\n1.2 mouth_open").unwrap());
    let frames: Vec<Vec<u8>> = (0..60).map(|t| actor.frame(t, 160).0).collect();
    let path = dir.path().join("actor.mp4");
    encode(&frames, 160, 160, 30, &["-c:v", "libx264", "-crf", "12", "-pix_fmt", "yuv420p"], &path);
    let mut src = open(&path).unwrap();
    assert!(src.describe().contains("160×160"), "{}", src.describe());
    let got = all_frames(src.as_mut());
    assert_eq!(got.len(), 60, "a 30 FPS file keeps every frame");
    for (i, (f, want)) in got.iter().zip(&frames).enumerate() {
        assert_eq!((f.width, f.height, f.index), (160, 160, i as u64));
        let err = f.rgb.iter().zip(want).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>() / want.len() as f64;
        assert!(err < 4.0, "frame {i} decodes close to what was encoded (mean error {err:.2})");
    }
    // Unpaced, the frames carry the video's own clock: 1/30 s apart.
    let dt = got[30].captured_at_us - got[0].captured_at_us;
    assert_eq!(dt, 1_000_000);
}

#[test]
fn a_23_98_fps_file_is_resampled_to_30_by_its_times() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("film.mkv");
    // 24 frames at 24000/1001 FPS: 1.001 s.
    let frames = numbered(24, 32, 24);
    encode(&frames, 32, 24, 24, &["-vf", "setpts=N*1001/24000/TB", "-c:v", "ffv1"], &path);
    let got = all_frames(open(&path).unwrap().as_mut());
    assert!((29..=31).contains(&got.len()), "1 s at 30 FPS: {} frames", got.len());
    for (k, f) in got.iter().enumerate() {
        let t = k as f64 / 30.0;
        let nearest = ((t * 24000.0 / 1001.0).round() as usize).min(23);
        assert_eq!(
            number_of(&f.rgb),
            nearest,
            "output frame {k} (t = {t:.3} s) shows the source frame nearest in time"
        );
    }
}

#[test]
fn a_variable_rate_file_keeps_each_frame_for_as_long_as_it_lasted() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vfr.mkv");
    // Frames 0–9 a tenth of a second apart, then 10–19 at 60 FPS: 1.0 s + 1/6 s.
    let frames = numbered(20, 32, 24);
    let pts = "setpts='if(lt(N,10),N/10,1+(N-10)/60)/TB'";
    // (Read at 60 FPS, so that the encoder's time base can hold the 1/60 s steps.)
    encode(&frames, 32, 24, 60, &["-vf", pts, "-fps_mode", "vfr", "-c:v", "ffv1"], &path);
    let got = all_frames(open(&path).unwrap().as_mut());
    let source_t = |i: usize| if i < 10 { i as f64 / 10.0 } else { 1.0 + (i - 10) as f64 / 60.0 };
    assert!((35..=37).contains(&got.len()), "1.15 s at 30 FPS: {} frames", got.len());
    for (k, f) in got.iter().enumerate() {
        let t = k as f64 / 30.0;
        let shown = number_of(&f.rgb);
        let best = (0..20).map(|i| (source_t(i) - t).abs()).fold(f64::MAX, f64::min);
        assert!(
            (source_t(shown) - t).abs() <= best + 1e-3,
            "output frame {k} (t = {t:.3} s) shows frame {shown}, at {:.3} s",
            source_t(shown)
        );
    }
    // The slow part's frames each show for three output frames.
    assert_eq!(got.iter().filter(|f| number_of(&f.rgb) == 4).count(), 3);
}

#[test]
fn a_truncated_file_ends_cleanly_where_its_whole_frames_do() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("whole.mkv");
    encode(&numbered(20, 64, 48), 64, 48, 30, &["-c:v", "ffv1"], &path);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mkv");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let got = all_frames(open(&cut).unwrap().as_mut());
    assert!(!got.is_empty() && got.len() < 20, "{} of 20 frames before the cut", got.len());
}

/// A phone held upright records its frames sideways and tags them with a rotation to show them
/// by; players turn them, and so do we (ffmpeg's own display rotation): the face comes upright.
#[test]
fn a_phone_recording_tagged_with_a_rotation_plays_turned_with_its_sound_left_out() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // 64×48 frames stored with their left half bright, and a sound track, as a phone's .mov.
    let (w, h) = (64, 48);
    let row: Vec<u8> = (0..w).flat_map(|x| [if x < w / 2 { 230u8 } else { 20 }; 3]).collect();
    let frames = vec![row.repeat(h); 30];
    let stored = dir.path().join("stored.mov");
    encode(
        &frames,
        w,
        h,
        30,
        &[
            "-f",
            "lavfi",
            "-t",
            "1",
            "-i",
            "sine=f=440",
            "-shortest",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-c:a",
            "aac",
        ],
        &stored,
    );
    let tagged = dir.path().join("phone.mov");
    // ffmpeg 6 and later tag with `-display_rotation`, ffmpeg 5 (Debian 12's) with a `rotate` tag.
    let tag = |before: &[&str], after: &[&str]| {
        Command::new("ffmpeg")
            .args(["-nostdin", "-loglevel", "quiet", "-y"])
            .args(before)
            .arg("-i")
            .arg(&stored)
            .args(["-c", "copy"])
            .args(after)
            .arg(&tagged)
            .status()
            .is_ok_and(|s| s.success())
    };
    assert!(
        tag(&["-display_rotation", "90"], &[]) || tag(&[], &["-metadata:s:v:0", "rotate=90"]),
        "ffmpeg tagged the file"
    );
    let got = all_frames(open(&tagged).unwrap().as_mut());
    assert_eq!(got.len(), 30);
    let f = &got[10];
    assert_eq!((f.width, f.height), (48, 64), "shown turned a quarter, as players show it");
    // The bright half is now the top or the bottom one (ffmpeg's display matrix: the bottom).
    let half = |top: bool| {
        let rows = if top { 0..32 } else { 32..64 };
        rows.flat_map(|y| f.rgb[y * 48 * 3..(y + 1) * 48 * 3].iter()).map(|&v| v as f64).sum::<f64>()
            / (32.0 * 48.0 * 3.0)
    };
    let (top, bottom) = (half(true), half(false));
    assert!((top - bottom).abs() > 150.0, "one half bright, the other dark: {top:.0} / {bottom:.0}");
}

#[test]
fn files_without_video_fail_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mp4");
    let e = open(&missing).err().expect("a missing file fails").to_string();
    assert!(e.contains("nope.mp4") && e.contains("no such file"), "{e}");
    if !have_ffmpeg() {
        return;
    }
    let text = dir.path().join("notes.mp4");
    std::fs::write(&text, "not a video at all\n").unwrap();
    let e = open(&text).err().expect("a text file fails").to_string();
    assert!(e.contains("notes.mp4") && e.contains("no video frames"), "{e}");
    // Sound only.
    let wav = dir.path().join("tone.wav");
    let ok = Command::new("ffmpeg")
        .args(["-nostdin", "-loglevel", "error", "-y", "-f", "lavfi", "-i", "sine=duration=0.5"])
        .arg(&wav)
        .status()
        .unwrap();
    assert!(ok.success());
    let e = open(&wav).err().expect("a sound file fails").to_string();
    assert!(e.contains("tone.wav") && e.contains("no video frames"), "{e}");
    // A cut mp4 (its index is at the end) cannot be opened at all.
    let mp4 = dir.path().join("a.mp4");
    encode(&numbered(10, 32, 24), 32, 24, 30, &["-c:v", "libx264", "-pix_fmt", "yuv420p"], &mp4);
    let bytes = std::fs::read(&mp4).unwrap();
    let cut: PathBuf = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    match open(&cut) {
        Err(e) => assert!(e.to_string().contains("cut.mp4"), "{e}"),
        Ok(mut s) => {
            let n = all_frames(s.as_mut()).len();
            assert!(n < 10, "a cut file ends early ({n} frames)");
        }
    }
}

#[test]
#[ignore = "needs ../shared"]
fn shared_the_real_video_plays_at_30_fps_for_its_whole_length() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/realface/cry_laugh.mp4");
    if !have_ffmpeg() {
        return;
    }
    let mut src = open(&path).unwrap();
    assert!(src.describe().contains("640×360"), "{}", src.describe());
    let got = all_frames(src.as_mut());
    // 472 frames at 24000/1001 FPS: 19.69 s, so 590 or 591 frames at 30 FPS.
    assert!((589..=592).contains(&got.len()), "{} frames", got.len());
    let last = got.last().unwrap();
    let span = last.captured_at_us - got[0].captured_at_us;
    assert!((19_500_000..19_800_000).contains(&span), "{span} µs");
}
