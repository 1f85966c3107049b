//! `replay:FILE`: a session recorded as MCAP ([`crate::recorder`]) played back as a camera, each
//! frame at its recorded time after the first (or as fast as it goes), with the actor's ground
//! truth when the file has it: the same frames on the same clock give the same events. The
//! file is untrusted input: a cut file ends in an error naming the last frame read, a frame
//! whose image does not decode or does not match its size is an error, times only go forward
//! and by less than a minute. [`convert`] turns the old recording format into MCAP.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use facepilot_data::actor::Truth;
use facepilot_data::recording::{MAGIC as OLD_MAGIC, MAX_GAP_US, MAX_PIXELS, RecordingReader};
use facepilot_protocol::now_us;

use crate::mcap_topics::{self as topics, ActorTruth, CompressedImage, FrameInfo};
use crate::recorder::{ImageFormat, RecordStats, SessionRecorder};
use crate::source::{Frame, FrameSource, Pace, SourceError};

/// The longest record a replay reads (a 4K PNG frame in base64 is well under this).
const MAX_RECORD: usize = 256 << 20;

/// Plays an MCAP session recording back.
pub struct ReplaySource {
    messages: mcap::io::MessageReader<BufReader<File>>,
    path: PathBuf,
    pace: Pace,
    /// The wall clock and the capture time of the first frame.
    start: Option<(Instant, u64, u64)>,
    last_us: u64,
    info: Option<FrameInfo>,
    truth: Option<ActorTruth>,
    frames: u64,
}

impl ReplaySource {
    /// Opens `path`, checking that it is an MCAP file (an old-format recording is named as such,
    /// with the command that converts it).
    pub fn open(path: &Path, pace: Pace) -> Result<Self, SourceError> {
        let bad = |message: String| SourceError::Replay { path: path.to_path_buf(), message };
        let mut f =
            File::open(path).map_err(|e| SourceError::Io { path: path.to_path_buf(), message: e.to_string() })?;
        let mut head = Vec::new();
        f.by_ref().take(OLD_MAGIC.len() as u64).read_to_end(&mut head).map_err(|e| bad(e.to_string()))?;
        if head.starts_with(OLD_MAGIC.as_bytes()) {
            return Err(bad(format!(
                "a recording in the old format: convert it with `facepilot convert-replay {} NEW.mcap`",
                path.display()
            )));
        }
        if !head.starts_with(mcap::MAGIC) {
            return Err(bad("not an MCAP recording".into()));
        }
        f.seek(SeekFrom::Start(0)).map_err(|e| bad(e.to_string()))?;
        let options = mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(MAX_RECORD);
        let messages = mcap::io::MessageReader::new_with_options(BufReader::new(f), options);
        Ok(Self {
            messages,
            path: path.to_path_buf(),
            pace,
            start: None,
            last_us: 0,
            info: None,
            truth: None,
            frames: 0,
        })
    }

    fn bad(&self, message: String) -> SourceError {
        SourceError::Replay { path: self.path.clone(), message }
    }

    /// The frame a `/camera` message completes.
    fn frame(&mut self, img: CompressedImage) -> Result<Frame, SourceError> {
        let n = self.frames;
        let info =
            self.info.take().ok_or_else(|| self.bad(format!("an image without its {} message", topics::FRAME)))?;
        let decoded = image::load_from_memory(&img.data)
            .map_err(|e| self.bad(format!("frame {}: the image does not decode: {e}", info.index)))?
            .to_rgb8();
        if (decoded.width() as usize, decoded.height() as usize) != (info.width, info.height)
            || info.width.saturating_mul(info.height) > MAX_PIXELS
        {
            return Err(self.bad(format!(
                "frame {}: the image is {}×{}, its header says {}×{}",
                info.index,
                decoded.width(),
                decoded.height(),
                info.width,
                info.height
            )));
        }
        let (wall0, first_us, base_us) =
            *self.start.get_or_insert_with(|| (Instant::now(), info.captured_at_us, now_us()));
        let t_us = info.captured_at_us.checked_sub(first_us).filter(|t| *t >= self.last_us);
        let Some(t_us) = t_us.filter(|t| t - self.last_us <= MAX_GAP_US || n == 0) else {
            return Err(self.bad(format!("frame {}: its time goes back or jumps by more than a minute", info.index)));
        };
        self.last_us = t_us;
        if let Pace::RealTime = self.pace {
            let due = wall0 + Duration::from_micros(t_us);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let truth = self.truth.take().filter(|t| t.frame == info.index);
        self.frames += 1;
        Ok(Frame {
            rgb: decoded.into_raw(),
            width: info.width,
            height: info.height,
            index: info.index,
            // The recorded spacing on today's clock: the event stage's timings replay as they were.
            captured_at_us: base_us + t_us,
            truth: truth.map(|t| Truth { face: (t.face[0], t.face[1], t.face[2]), performing: t.performing }),
        })
    }
}

impl FrameSource for ReplaySource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        loop {
            let Some(next) = self.messages.next() else { return Ok(None) };
            let m = next.map_err(|e| {
                let after = if self.frames == 0 {
                    "before the first frame".to_string()
                } else {
                    format!("after {} frames", self.frames)
                };
                self.bad(format!("{e} ({after}; a truncated or damaged file?)"))
            })?;
            let parse_err = |e: serde_json::Error| format!("a {} message: {e}", m.channel.topic);
            match m.channel.topic.as_str() {
                topics::FRAME => self.info = Some(serde_json::from_slice(&m.data).map_err(|e| self.bad(parse_err(e)))?),
                topics::ACTOR => {
                    self.truth = Some(serde_json::from_slice(&m.data).map_err(|e| self.bad(parse_err(e)))?)
                }
                topics::CAMERA => {
                    let img: CompressedImage = serde_json::from_slice(&m.data).map_err(|e| self.bad(parse_err(e)))?;
                    return self.frame(img).map(Some);
                }
                _ => {} // what the recognizer and the robot did: for people and their tools
            }
        }
    }
    fn fps(&self) -> f32 {
        30.0
    }
    fn describe(&self) -> String {
        format!("replay of {}", self.path.display())
    }
}

/// `facepilot convert-replay OLD NEW.mcap`: an old-format recording (`facepilot-recording 1`)
/// as an MCAP session recording, frames and ground truth; `classes` name the probabilities
/// channel (empty in a converted file).
pub fn convert(old: &Path, new: &Path, classes: &[String]) -> Result<RecordStats, SourceError> {
    let f = File::open(old).map_err(|e| SourceError::Io { path: old.to_path_buf(), message: e.to_string() })?;
    let mut input = RecordingReader::new(std::io::BufReader::new(f))
        .map_err(|message| SourceError::Replay { path: old.to_path_buf(), message })?;
    let mut out = SessionRecorder::create(new, classes, ImageFormat::Png)?;
    // Times on today's clock, as a live recording has them.
    let base = now_us();
    while let Some((h, rgb)) =
        input.next_frame().map_err(|message| SourceError::Replay { path: old.to_path_buf(), message })?
    {
        let truth = h.face.map(|f| Truth { face: (f[0], f[1], f[2]), performing: h.performing });
        out.frame(&Frame {
            rgb,
            width: h.width,
            height: h.height,
            index: h.index,
            captured_at_us: base + h.t_us,
            truth,
        })?;
    }
    out.finish()
}
