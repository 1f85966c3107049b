//! `video:FILE`: any file the system's ffmpeg decodes, through ffmpeg itself (a child process
//! writing raw RGB to a pipe; `scripts/setup.sh` installs it). Each frame keeps the stream's own
//! presentation time (ffmpeg's `showinfo` filter reports it on stderr, one line per frame, in
//! output order), and the frames are resampled to the model's 30 FPS by those times: a 23.98 FPS
//! file repeats a frame now and then, a 60 FPS one skips every other, a variable-rate file shows
//! each frame for as long as it really lasted.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use facepilot_protocol::time::now_us;

use crate::source::{Frame, FrameSource, Pace, SourceError};

/// The rate frames are resampled to: the model's window.
pub const VIDEO_FPS: f64 = facepilot_data::clip::FPS as f64;

/// Starts the ffmpeg that `cmd` sets up; no ffmpeg on PATH is a clear error naming `path`.
pub(crate) fn spawn_ffmpeg(cmd: &mut Command, path: &Path) -> Result<Child, SourceError> {
    cmd.spawn().map_err(|e| SourceError::Video {
        path: path.to_path_buf(),
        message: match e.kind() {
            std::io::ErrorKind::NotFound => {
                "ffmpeg is not installed (not on PATH); scripts/setup.sh installs it".into()
            }
            _ => format!("starting ffmpeg: {e}"),
        },
    })
}

/// How long to wait for ffmpeg's next frame before calling the file broken (a slow first
/// decode of a large file takes well under this).
const FRAME_TIMEOUT: Duration = Duration::from_secs(20);

/// What ffmpeg says about each frame it hands on, and how it ended.
enum Said {
    /// A frame's presentation time (s; `None` when it has none) and size.
    Frame { pts_s: Option<f64>, width: usize, height: usize },
    /// ffmpeg closed stderr; the last lines it wrote that were not frame reports.
    Done(Vec<String>),
}

/// One decoded frame at its own time.
struct Decoded {
    rgb: Vec<u8>,
    width: usize,
    height: usize,
    pts_s: f64,
}

/// A video file, decoded by ffmpeg and resampled to [`VIDEO_FPS`].
pub struct VideoSource {
    path: PathBuf,
    child: Child,
    stdout: ChildStdout,
    said: Receiver<Said>,
    /// ffmpeg's last words, once it has ended.
    last_words: Option<Vec<String>>,
    /// The frame on show and the one after it (by presentation time).
    current: Option<Decoded>,
    next: Option<Decoded>,
    /// The first frame's presentation time: times count from it.
    first_pts: Option<f64>,
    ended: bool,
    index: u64,
    pace: Pace,
    start: Option<(Instant, u64)>,
}

/// The fields of one `showinfo` frame line, `n: 3 pts: 12012 pts_time:0.5005 … s:640x360 …`:
/// its time (`None` for a frame without one) and size; `None` for any other line.
fn parse_showinfo(line: &str) -> Option<(Option<f64>, usize, usize)> {
    let info = line.split("Parsed_showinfo").nth(1)?;
    if !info.contains(" n:") {
        return None;
    }
    let size = info.split(" s:").nth(1)?.split_whitespace().next()?;
    let (w, h) = size.split_once('x')?;
    let pts = info.split("pts_time:").nth(1).and_then(|p| p.split_whitespace().next()?.parse::<f64>().ok());
    Some((pts.filter(|p| p.is_finite()), w.parse().ok()?, h.parse().ok()?))
}

impl VideoSource {
    /// Starts ffmpeg on `path`; fails at once when the file or ffmpeg is missing, and on the
    /// first frame when the file has no video ffmpeg can decode.
    pub fn open(path: &Path, pace: Pace) -> Result<Self, SourceError> {
        let err = |message: String| SourceError::Video { path: path.to_path_buf(), message };
        if !path.is_file() {
            return Err(SourceError::Io { path: path.to_path_buf(), message: "no such file".into() });
        }
        let mut child = spawn_ffmpeg(
            Command::new("ffmpeg")
                .args(["-nostdin", "-nostats", "-hide_banner", "-loglevel", "info", "-i"])
                .arg(path)
                // The first video stream, every decoded frame as it is (no rate conversion: we
                // resample by the frames' own times), as raw RGB.
                .args(["-map", "0:v:0", "-an", "-sn", "-dn", "-vf", "showinfo=checksum=0", "-fps_mode", "passthrough"])
                .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
            path,
        )?;
        let (Some(stdout), Some(stderr)) = (child.stdout.take(), child.stderr.take()) else {
            let _ = child.kill();
            return Err(err("ffmpeg's pipes did not open".into()));
        };
        let (tx, said) = channel();
        std::thread::Builder::new()
            .name("ffmpeg-stderr".into())
            .spawn(move || {
                let mut tail: Vec<String> = Vec::new();
                for line in BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    if let Some((pts_s, width, height)) = parse_showinfo(&line) {
                        if tx.send(Said::Frame { pts_s, width, height }).is_err() {
                            return;
                        }
                    } else if !line.contains("Parsed_showinfo") {
                        tail.push(line);
                        if tail.len() > 8 {
                            tail.remove(0);
                        }
                    }
                }
                let _ = tx.send(Said::Done(tail));
            })
            .map_err(|e| err(format!("starting ffmpeg's reader: {e}")))?;
        let mut s = Self {
            path: path.to_path_buf(),
            child,
            stdout,
            said,
            last_words: None,
            current: None,
            next: None,
            first_pts: None,
            ended: false,
            index: 0,
            pace,
            start: None,
        };
        s.current = s.decode()?;
        if s.current.is_none() {
            let words = s.last_words.clone().unwrap_or_default();
            let why = words.iter().rev().find(|l| !l.trim().is_empty()).cloned().unwrap_or_default();
            return Err(err(if why.is_empty() {
                "no video frames in it".into()
            } else {
                format!("no video frames: {why}")
            }));
        }
        s.first_pts = s.current.as_ref().map(|d| d.pts_s);
        s.next = s.decode()?;
        Ok(s)
    }

    /// The next frame in the stream's order; `None` at its end (a truncated file ends where
    /// its last whole frame does).
    fn decode(&mut self) -> Result<Option<Decoded>, SourceError> {
        if self.last_words.is_some() {
            return Ok(None);
        }
        let (pts_s, width, height) = match self.said.recv_timeout(FRAME_TIMEOUT) {
            // A frame without a time of its own lasts one frame of the model's rate.
            Ok(Said::Frame { pts_s, width, height }) => {
                let after = self.next.as_ref().or(self.current.as_ref()).map(|d| d.pts_s + 1.0 / VIDEO_FPS);
                (pts_s.or(after).unwrap_or(0.0), width, height)
            }
            Ok(Said::Done(words)) => {
                self.last_words = Some(words);
                let _ = self.child.wait();
                return Ok(None);
            }
            Err(RecvTimeoutError::Disconnected) => {
                self.last_words = Some(Vec::new());
                return Ok(None);
            }
            Err(RecvTimeoutError::Timeout) => {
                let _ = self.child.kill();
                return Err(SourceError::Video {
                    path: self.path.clone(),
                    message: format!("ffmpeg gave no frame for {} s", FRAME_TIMEOUT.as_secs()),
                });
            }
        };
        if width == 0 || height == 0 || width > 16384 || height > 16384 {
            return Err(SourceError::Video {
                path: self.path.clone(),
                message: format!("ffmpeg reports a {width}×{height} frame"),
            });
        }
        let mut rgb = vec![0u8; width * height * 3];
        match self.stdout.read_exact(&mut rgb) {
            Ok(()) => Ok(Some(Decoded { rgb, width, height, pts_s })),
            // ffmpeg reported the frame but ended before writing all of it: the end.
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                self.last_words = Some(Vec::new());
                Ok(None)
            }
            Err(e) => {
                Err(SourceError::Video { path: self.path.clone(), message: format!("reading ffmpeg's frames: {e}") })
            }
        }
    }
}

impl FrameSource for VideoSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if self.ended {
            return Ok(None);
        }
        let first = self.first_pts.unwrap_or(0.0);
        let t = self.index as f64 / VIDEO_FPS;
        // Show the source frame nearest this output time: move on while the next one is nearer.
        while let (Some(cur), Some(next)) = (&self.current, &self.next) {
            // (A frame whose time goes back, in a broken file, is passed over.)
            let nearer = (next.pts_s - first - t).abs() <= (t - (cur.pts_s - first)).abs();
            if nearer || next.pts_s <= cur.pts_s {
                self.current = self.next.take();
                self.next = self.decode()?;
            } else {
                break;
            }
        }
        let Some(cur) = &self.current else { return Ok(None) };
        // Past the last frame by more than half a frame of its own: the end.
        if self.next.is_none() && t - (cur.pts_s - first) > 0.5 / VIDEO_FPS + 1e-6 {
            self.ended = true;
            return Ok(None);
        }
        // The copy before the time stamp: the frame is "captured" when it is ready to use.
        let (rgb, width, height) = (cur.rgb.clone(), cur.width, cur.height);
        let offset_us = (t * 1e6).round() as u64;
        let captured_at_us = match self.pace {
            Pace::RealTime => {
                let (start, _) = *self.start.get_or_insert_with(|| (Instant::now(), 0));
                let due = start + Duration::from_micros(offset_us);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
                now_us()
            }
            // Unpaced, frames carry the video's own clock, so the event stage's timing rules
            // see the recording's real timing.
            Pace::Fast => self.start.get_or_insert_with(|| (Instant::now(), now_us())).1 + offset_us,
        };
        let f = Frame { rgb, width, height, index: self.index, captured_at_us, truth: None };
        self.index += 1;
        Ok(Some(f))
    }
    fn fps(&self) -> f32 {
        VIDEO_FPS as f32
    }
    fn describe(&self) -> String {
        let size = self.current.as_ref().map(|c| format!(", {}×{}", c.width, c.height)).unwrap_or_default();
        format!("video {}{size}, resampled to {VIDEO_FPS} FPS", self.path.display())
    }
}

impl Drop for VideoSource {
    fn drop(&mut self) {
        // A session that ends before the file does leaves no ffmpeg behind.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::parse_showinfo;

    #[test]
    fn showinfo_lines_give_time_and_size() {
        let l = "[Parsed_showinfo_0 @ 0x55d] n:   3 pts:  12012 pts_time:0.5005  duration:   1001 \
                 duration_time:0.0417 fmt:yuv420p cl:left sar:1/1 s:640x360 i:P iskey:0 type:B";
        assert_eq!(parse_showinfo(l), Some((Some(0.5005), 640, 360)));
        let l = "[Parsed_showinfo_0 @ 0x55d] n:   4 pts: NOPTS pts_time:NOPTS pos: -1 fmt:rgb24 s:8x6 i:P";
        assert_eq!(parse_showinfo(l), Some((None, 8, 6)));
        assert_eq!(parse_showinfo("[Parsed_showinfo_0 @ 0x55d] config in time_base: 1/24000"), None);
        assert_eq!(parse_showinfo("[Parsed_showinfo_0 @ 0x55d]   side data - User Data Unregistered:"), None);
        assert_eq!(parse_showinfo("Input #0, mov,mp4,m4a,3gp,3g2,mj2, from 'a.mp4':"), None);
    }
}
