//! Writes frames to a video file through ffmpeg (a child process reading raw RGB on its stdin):
//! what an enrollment keeps of its session, small enough to keep (a 2-minute 640×480 session is
//! about 3 GB raw and tens of MB as h264) and played back by `video:FILE` like any video.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::source::SourceError;
use crate::video::spawn_ffmpeg;

/// A video being written at a constant frame rate; every frame must have the first one's size.
pub struct VideoWriter {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
    size: (usize, usize),
    frames: u64,
}

impl VideoWriter {
    /// Starts ffmpeg writing `path` (its container from the extension, e.g. `.mkv`) as h264 at
    /// `fps`, with full chroma and little loss, so that training again from it sees what the
    /// session saw.
    pub fn create(path: &Path, width: usize, height: usize, fps: f32) -> Result<Self, SourceError> {
        let err = |message: String| SourceError::Video { path: path.to_path_buf(), message };
        if width < 2 || height < 2 || !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(err(format!("h264 needs an even frame size, not {width}×{height}")));
        }
        let mut child = spawn_ffmpeg(
            Command::new("ffmpeg")
                .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
                .arg(format!("{width}x{height}"))
                .arg("-framerate")
                .arg(format!("{fps}"))
                .args(["-i", "-", "-c:v", "libx264", "-preset", "veryfast", "-crf", "12", "-pix_fmt", "yuv444p"])
                .arg(path)
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .stderr(Stdio::piped()),
            path,
        )?;
        let stdin = child.stdin.take();
        Ok(Self { child, stdin, path: path.to_path_buf(), size: (width, height), frames: 0 })
    }

    /// Appends a frame of `width × height × 3` RGB bytes.
    pub fn write(&mut self, rgb: &[u8], width: usize, height: usize) -> Result<(), SourceError> {
        if (width, height) != self.size || rgb.len() != width * height * 3 {
            return Err(SourceError::Video {
                path: self.path.clone(),
                message: format!(
                    "a {width}×{height} frame ({} bytes) in a {}×{} video",
                    rgb.len(),
                    self.size.0,
                    self.size.1
                ),
            });
        }
        let stdin = self.stdin.as_mut().ok_or_else(|| SourceError::Video {
            path: self.path.clone(),
            message: "the video is already finished".into(),
        })?;
        if let Err(e) = stdin.write_all(rgb) {
            let why = self.ffmpeg_words();
            return Err(SourceError::Video {
                path: self.path.clone(),
                message: format!("ffmpeg stopped ({e}): {why}"),
            });
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames written.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn ffmpeg_words(&mut self) -> String {
        let mut words = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut words);
        }
        words.trim().lines().last().unwrap_or("no message").to_string()
    }

    /// Closes the video and waits for ffmpeg to write its end.
    pub fn finish(mut self) -> Result<PathBuf, SourceError> {
        drop(self.stdin.take());
        let status = self
            .child
            .wait()
            .map_err(|e| SourceError::Video { path: self.path.clone(), message: format!("waiting for ffmpeg: {e}") })?;
        if !status.success() {
            let why = self.ffmpeg_words();
            return Err(SourceError::Video {
                path: self.path.clone(),
                message: format!("ffmpeg failed ({status}): {why}"),
            });
        }
        Ok(self.path.clone())
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        // Finished or not, no ffmpeg is left behind; an unfinished file is what ffmpeg had written.
        drop(self.stdin.take());
        let _ = self.child.wait();
    }
}
