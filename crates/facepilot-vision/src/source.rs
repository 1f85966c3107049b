//! Frame sources behind one trait, each frame timestamped at capture: the synthetic actor (the
//! embedded default, with ground truth), an image folder, a recorded session, a camera
//! (feature `camera`), a video file ([`crate::video`]). `--record FILE` writes what any source
//! produced as MCAP ([`crate::recorder`]), `replay:FILE` plays it ([`crate::replay`]).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use facepilot_data::actor::{Actor, Script, Truth};
use facepilot_protocol::time::now_us;

/// One captured frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Interleaved RGB, `width × height × 3`.
    pub rgb: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Frame number from the start of the source.
    pub index: u64,
    /// Capture time, µs on the wall clock ([`now_us`]).
    pub captured_at_us: u64,
    /// What is really in it (synthetic sources).
    pub truth: Option<Truth>,
}

/// Why a source cannot give frames.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The source description is not one we know.
    #[error("unknown source {0:?}: use synthetic[:SUBJECT], frames:DIR[@FPS], video:FILE, replay:FILE or camera[:N]")]
    Unknown(String),
    /// A folder or file that is not there or not readable.
    #[error("{path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A frame that cannot be decoded.
    #[error("{path}: unreadable frame: {message}")]
    BadFrame {
        /// The frame's file.
        path: PathBuf,
        /// The decoder's words.
        message: String,
    },
    /// A recording that is not one, or is cut short.
    #[error("{path}: {message}")]
    Replay {
        /// The recording.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A video file ffmpeg cannot decode, or no ffmpeg.
    #[error("{path}: {message}")]
    Video {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// No camera (or the camera feature is off).
    #[error("camera {index}: {message}")]
    Camera {
        /// Camera index.
        index: u32,
        /// Why not.
        message: String,
    },
}

/// A source of timestamped frames.
pub trait FrameSource: Send {
    /// The next frame; `Ok(None)` at the end of a finite source.
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError>;
    /// Frames per second it delivers at (0 when unknown).
    fn fps(&self) -> f32;
    /// A short description.
    fn describe(&self) -> String;
    /// The synthetic actor behind it, if it has one (the demo's pilot steers it live).
    fn actor_mut(&mut self) -> Option<&mut Actor> {
        None
    }
}

/// Paces a source to its frame rate, or not at all.
#[derive(Debug, Clone, Copy)]
pub enum Pace {
    /// Deliver frames at the source's rate, as a camera would.
    RealTime,
    /// As fast as the consumer takes them.
    Fast,
}

struct Pacer {
    pace: Pace,
    start: Option<Instant>,
    fps: f32,
}

impl Pacer {
    fn wait(&mut self, index: u64) {
        if let Pace::RealTime = self.pace {
            let start = *self.start.get_or_insert_with(Instant::now);
            let due = start + Duration::from_secs_f64(index as f64 / self.fps as f64);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }
}

/// The synthetic actor performing a script in front of a `size × size` camera at 30 FPS.
pub struct SyntheticSource {
    actor: Actor,
    size: usize,
    frames: u64,
    index: u64,
    pacer: Pacer,
    subject: u64,
    clock0: Option<u64>,
}

impl SyntheticSource {
    /// `subject` performing `script` for `seconds`.
    pub fn new(subject: u64, seed: u64, script: &Script, seconds: f32, size: usize, pace: Pace) -> Self {
        Self::with_actor(Actor::new(subject, seed, script), subject, seconds, size, pace)
    }

    /// `actor` (of `subject`) in front of the camera for `seconds`.
    pub fn with_actor(actor: Actor, subject: u64, seconds: f32, size: usize, pace: Pace) -> Self {
        Self {
            actor,
            size,
            frames: (seconds * facepilot_data::clip::FPS).ceil() as u64,
            index: 0,
            pacer: Pacer { pace, start: None, fps: facepilot_data::clip::FPS },
            subject,
            clock0: None,
        }
    }

    /// The actor (its performances are the ground truth).
    pub fn actor(&self) -> &Actor {
        &self.actor
    }
}

impl FrameSource for SyntheticSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if self.index >= self.frames {
            return Ok(None);
        }
        self.pacer.wait(self.index);
        let (rgb, truth) = self.actor.frame(self.index, self.size);
        // Unpaced, frames carry the actor's own clock (30 FPS from the first frame), so the
        // event stage's cool-downs and face-lost rule see the performance's real timing.
        let captured_at_us = match self.pacer.pace {
            Pace::RealTime => now_us(),
            Pace::Fast => *self.clock0.get_or_insert_with(now_us) + self.index * 1_000_000 / 30,
        };
        let f =
            Frame { rgb, width: self.size, height: self.size, index: self.index, captured_at_us, truth: Some(truth) };
        self.index += 1;
        Ok(Some(f))
    }
    fn fps(&self) -> f32 {
        self.pacer.fps
    }
    fn describe(&self) -> String {
        format!("synthetic actor (subject {}, {}² at 30 FPS)", self.subject, self.size)
    }
    fn actor_mut(&mut self) -> Option<&mut Actor> {
        Some(&mut self.actor)
    }
}

/// An image sequence: the PNG/JPEG files of a folder in name order, taken at `rate` frames per
/// second and delivered at the model's 30 FPS, as a video is: each frame at k/30 s shows the
/// file nearest that time (a 25 FPS folder repeats one now and then, a 60 FPS one skips every
/// other).
pub struct FolderSource {
    dir: PathBuf,
    files: Vec<PathBuf>,
    rate: f64,
    index: u64,
    pacer: Pacer,
    clock0: Option<u64>,
    /// The last file decoded (its place in `files`, size and pixels), for a repeated frame.
    last: Option<(usize, usize, usize, Vec<u8>)>,
}

impl FolderSource {
    /// Lists `dir`, whose frames were taken at `rate` FPS; paced at 30 FPS when `pace` is real
    /// time.
    pub fn open(dir: &Path, rate: f32, pace: Pace) -> Result<Self, SourceError> {
        let files = facepilot_data::dataset::pictures_in(dir)
            .map_err(|e| SourceError::Io { path: dir.to_path_buf(), message: e.to_string() })?;
        if files.is_empty() {
            return Err(SourceError::Io { path: dir.to_path_buf(), message: "no PNG or JPEG frames in it".into() });
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
            rate: f64::from(rate),
            index: 0,
            pacer: Pacer { pace, start: None, fps: facepilot_data::clip::FPS },
            clock0: None,
            last: None,
        })
    }

    /// The file shown at the `k`th frame at 30 FPS: the folder's own rate resampled.
    fn file_at(&self, k: u64) -> usize {
        (k as f64 * self.rate / fps30()).round() as usize
    }
}

impl FrameSource for FolderSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let file = self.file_at(self.index);
        let Some(path) = self.files.get(file).cloned() else { return Ok(None) };
        self.pacer.wait(self.index);
        if self.last.as_ref().is_none_or(|l| l.0 != file) {
            let img = image::open(&path)
                .map_err(|e| SourceError::BadFrame { path: path.clone(), message: e.to_string() })?
                .to_rgb8();
            self.last = Some((file, img.width() as usize, img.height() as usize, img.into_raw()));
        }
        // The pixels move out unless the next frame shows this file again (a slower folder).
        let next = self.file_at(self.index + 1);
        let (_, width, height, rgb) =
            if next == file { self.last.clone() } else { self.last.take() }.expect("decoded above");
        // Unpaced, frames carry the folder's own clock (30 FPS from the first frame), as a
        // video's do: the votes, cool-downs and face-lost rule, and a labels file's times, see
        // the recording's timing, not how fast it decodes.
        let captured_at_us = match self.pacer.pace {
            Pace::RealTime => now_us(),
            Pace::Fast => *self.clock0.get_or_insert_with(now_us) + (self.index as f64 * 1e6 / fps30()).round() as u64,
        };
        let f = Frame { width, height, rgb, index: self.index, captured_at_us, truth: None };
        self.index += 1;
        Ok(Some(f))
    }
    fn fps(&self) -> f32 {
        self.pacer.fps
    }
    fn describe(&self) -> String {
        let rate = if self.rate == fps30() { String::new() } else { format!(" at {} FPS, resampled to 30", self.rate) };
        format!("{} frames from {}{rate}", self.files.len(), self.dir.display())
    }
}

fn fps30() -> f64 {
    f64::from(facepilot_data::clip::FPS)
}

/// Options for [`open`].
#[derive(Debug, Clone)]
pub struct SourceOptions {
    /// Real time or as fast as possible.
    pub pace: Pace,
    /// Seconds the synthetic actor performs.
    pub seconds: f32,
    /// Its script (default: random).
    pub script: Option<Script>,
    /// Seconds the synthetic actor keeps a neutral face before its script (while the loop
    /// calibrates on its rest).
    pub rest_s: f32,
    /// Seed of the synthetic actor's look and behaviour.
    pub seed: u64,
    /// Seed of the synthetic actor's room (light, background) instead of `seed`'s.
    pub stage_seed: Option<u64>,
    /// Side of the synthetic camera's frames.
    pub size: usize,
    /// Frame rate of image folders.
    pub folder_fps: f32,
}

impl Default for SourceOptions {
    fn default() -> Self {
        Self {
            pace: Pace::RealTime,
            seconds: 60.0,
            script: None,
            rest_s: 0.0,
            seed: 0,
            stage_seed: None,
            size: 160,
            folder_fps: 30.0,
        }
    }
}

/// `DIR@FPS` (a folder extracted at another rate than 30 FPS, say `frames:clip@25`) as the
/// folder and its rate; a folder whose own name ends so, or no rate after the `@`, is `DIR`.
fn folder_rate(arg: &str, default_fps: f32) -> (&str, f32) {
    match arg.rsplit_once('@') {
        Some((dir, fps)) if !Path::new(arg).is_dir() => match fps.parse::<f32>() {
            Ok(fps) if fps.is_finite() && fps > 0.0 => (dir, fps),
            _ => (arg, default_fps),
        },
        _ => (arg, default_fps),
    }
}

/// Opens a source from its description: `synthetic[:SUBJECT]`, `frames:DIR[@FPS]`,
/// `video:FILE`, `replay:FILE`, `camera[:N]`.
pub fn open(spec: &str, o: &SourceOptions) -> Result<Box<dyn FrameSource>, SourceError> {
    let (kind, arg) = spec.split_once(':').unwrap_or((spec, ""));
    match kind {
        "synthetic" => {
            let subject =
                if arg.is_empty() { 90_000 } else { arg.parse().map_err(|_| SourceError::Unknown(spec.into()))? };
            let script =
                o.script.clone().unwrap_or_else(|| Script::random(o.seconds - o.rest_s, o.seed)).delayed(o.rest_s);
            let actor = Actor::staged(subject, o.seed, o.stage_seed.unwrap_or(o.seed), &script);
            Ok(Box::new(SyntheticSource::with_actor(actor, subject, o.seconds, o.size, o.pace)))
        }
        "frames" if !arg.is_empty() => {
            let (dir, fps) = folder_rate(arg, o.folder_fps);
            Ok(Box::new(FolderSource::open(Path::new(dir), fps, o.pace)?))
        }
        "replay" if !arg.is_empty() => Ok(Box::new(crate::replay::ReplaySource::open(Path::new(arg), o.pace)?)),
        "video" if !arg.is_empty() => Ok(Box::new(crate::video::VideoSource::open(Path::new(arg), o.pace)?)),
        "camera" => {
            let index = if arg.is_empty() { 0 } else { arg.parse().map_err(|_| SourceError::Unknown(spec.into()))? };
            crate::camera::open(index)
        }
        _ => Err(SourceError::Unknown(spec.into())),
    }
}
