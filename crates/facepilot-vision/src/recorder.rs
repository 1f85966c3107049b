//! `--record FILE`: the session as an MCAP file ([`crate::mcap_topics`] says what it holds).
//! The loop hands each frame, its recognition, the commands, acks and robot states to a
//! writer thread, which encodes the images (PNG, or JPEG with `--record-jpeg`) off the loop's
//! thread; a bounded queue keeps memory flat and makes the loop wait rather than drop a frame,
//! since a replay must see every one.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use facepilot_model::infer::argmax;
use facepilot_protocol::message::{Ack, RobotState};
use facepilot_protocol::now_us;
use image::ImageEncoder;
use mcap::records::MessageHeader;

use crate::blazeface::Detection;
use crate::events::Event;
use crate::face::FaceBox;
use crate::live::Sent;
use crate::mcap_topics::{self as topics, AckInfo, ActorTruth, CommandInfo, EventInfo, FaceInfo, FrameInfo, Time};
use crate::pipeline::FrameOutput;
use crate::source::{Frame, SourceError};

/// Frames the writer may fall behind by before the loop waits for it (about 2 s at 30 FPS).
const QUEUE: usize = 64;

/// How images are stored.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ImageFormat {
    /// Lossless: a replay is exact.
    #[default]
    Png,
    /// Smaller, lossy (quality 90): a replay is close, not exact.
    Jpeg,
}

/// What the recording holds, once finished.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Frames written.
    pub frames: u64,
    /// Messages written, all channels.
    pub messages: u64,
}

/// What a frame's recognition left, for the file (the crop itself is not kept).
struct Recognized {
    frame: u64,
    captured_at_us: u64,
    face: Option<FaceBox>,
    detection: Option<Detection>,
    probabilities: Option<Vec<f32>>,
    events: Vec<Event>,
    calibrating: bool,
}

enum Item {
    Frame(Frame),
    Recognized(Recognized),
    Sent(CommandInfo),
    Ack(AckInfo),
    State(RobotState),
}

/// Writes a session as MCAP on a thread of its own.
pub struct SessionRecorder {
    tx: Option<SyncSender<Item>>,
    worker: Option<JoinHandle<Result<RecordStats, String>>>,
    path: PathBuf,
}

impl SessionRecorder {
    /// Creates `path`; `classes` are the model's (the probabilities channel names them).
    pub fn create(path: &Path, classes: &[String], format: ImageFormat) -> Result<Self, SourceError> {
        let io = |message: String| SourceError::Io { path: path.to_path_buf(), message };
        let file = File::create(path).map_err(|e| io(e.to_string()))?;
        let mut out = mcap::WriteOptions::new()
            .compression(None)
            .profile(topics::PROFILE)
            .library(topics::LIBRARY)
            .create(BufWriter::new(file))
            .map_err(|e| io(e.to_string()))?;
        let mut channels = HashMap::new();
        for (topic, name, schema) in topics::schemas(classes) {
            let schema_id =
                out.add_schema(name, "jsonschema", schema.to_string().as_bytes()).map_err(|e| io(e.to_string()))?;
            let id = out.add_channel(schema_id, topic, "json", &Default::default()).map_err(|e| io(e.to_string()))?;
            channels.insert(topic, id);
        }
        let (tx, rx) = sync_channel(QUEUE);
        let writer = Writer {
            out,
            channels,
            sequence: HashMap::new(),
            classes: classes.to_vec(),
            format,
            stats: RecordStats::default(),
        };
        let worker = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer.run(rx))
            .map_err(|e| io(e.to_string()))?;
        Ok(Self { tx: Some(tx), worker: Some(worker), path: path.to_path_buf() })
    }

    /// Appends a frame (and the actor's ground truth, when it has one).
    pub fn frame(&mut self, f: &Frame) -> Result<(), SourceError> {
        self.send(Item::Frame(f.clone()))
    }

    /// Appends what the recognizer made of frame `f`: its face, probabilities and events.
    pub fn recognized(&mut self, f: &Frame, out: &FrameOutput) -> Result<(), SourceError> {
        self.send(Item::Recognized(Recognized {
            frame: f.index,
            captured_at_us: f.captured_at_us,
            face: out.face,
            detection: out.detection,
            probabilities: out.probabilities.clone(),
            events: out.events.clone(),
            calibrating: out.calibrating,
        }))
    }

    /// Appends a command the loop sent.
    pub fn sent(&mut self, s: &Sent) -> Result<(), SourceError> {
        self.send(Item::Sent(CommandInfo {
            seq: s.seq,
            command: s.command.to_string(),
            gesture: s.gesture.clone(),
            frame: s.frame,
            captured_at_us: s.captured_at_us,
            sent_at_us: s.sent_at_us,
            detection_delay_ms: s.sent_at_us.saturating_sub(s.captured_at_us) as f64 / 1e3,
        }))
    }

    /// Appends the robot's ack of `command`, and the state it carried.
    pub fn ack(&mut self, ack: &Ack, command: &str, round_trip_us: u64) -> Result<(), SourceError> {
        let status = serde_json::to_value(ack.status).ok().and_then(|v| v.as_str().map(str::to_string));
        self.send(Item::Ack(AckInfo {
            seq: ack.seq,
            command: command.to_string(),
            status: status.unwrap_or_default(),
            reason: ack.reason.clone(),
            executed_at_us: ack.executed_at_us,
            round_trip_ms: round_trip_us as f64 / 1e3,
        }))?;
        self.state(&ack.state)
    }

    /// Appends a robot state.
    pub fn state(&mut self, s: &RobotState) -> Result<(), SourceError> {
        self.send(Item::State(s.clone()))
    }

    /// Writes what is queued and the file's index; what the file holds.
    pub fn finish(mut self) -> Result<RecordStats, SourceError> {
        self.tx = None;
        self.join()
    }

    fn send(&mut self, item: Item) -> Result<(), SourceError> {
        let Some(tx) = &self.tx else { return Ok(()) };
        if tx.send(item).is_ok() {
            return Ok(());
        }
        // The writer stopped on an error: say which.
        self.tx = None;
        self.join().map(|_| ())
    }

    fn join(&mut self) -> Result<RecordStats, SourceError> {
        let io = |message: String| SourceError::Io { path: self.path.clone(), message };
        match self.worker.take() {
            Some(w) => w.join().map_err(|_| io("the recorder's thread panicked".into()))?.map_err(io),
            None => Err(io("the recording was already closed after an error".into())),
        }
    }
}

impl Drop for SessionRecorder {
    fn drop(&mut self) {
        // An early return of the loop still leaves a readable file.
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

struct Writer {
    out: mcap::Writer<BufWriter<File>>,
    channels: HashMap<&'static str, u16>,
    sequence: HashMap<u16, u32>,
    classes: Vec<String>,
    format: ImageFormat,
    stats: RecordStats,
}

impl Writer {
    fn run(mut self, rx: Receiver<Item>) -> Result<RecordStats, String> {
        for item in rx {
            self.item(item)?;
        }
        self.out.finish().map_err(|e| e.to_string())?;
        Ok(self.stats)
    }

    fn item(&mut self, item: Item) -> Result<(), String> {
        match item {
            Item::Frame(f) => {
                let t = Time::from_us(f.captured_at_us);
                if let Some(truth) = &f.truth {
                    let gesture = truth.performing.and_then(facepilot_gestures::gesture_name).map(str::to_string);
                    let face = [truth.face.0, truth.face.1, truth.face.2];
                    let a = ActorTruth { frame: f.index, face, performing: truth.performing, gesture };
                    self.json(topics::ACTOR, f.captured_at_us, &a)?;
                }
                let info =
                    FrameInfo { index: f.index, captured_at_us: f.captured_at_us, width: f.width, height: f.height };
                self.json(topics::FRAME, f.captured_at_us, &info)?;
                let (data, format) = encode(&f, self.format)?;
                let img =
                    topics::CompressedImage { timestamp: t, frame_id: "camera".into(), data, format: format.into() };
                self.json(topics::CAMERA, f.captured_at_us, &img)?;
                self.stats.frames += 1;
            }
            Item::Recognized(r) => self.recognized(r)?,
            Item::Sent(c) => self.json(topics::COMMANDS, c.sent_at_us, &c)?,
            Item::Ack(a) => self.json(topics::ACKS, now_us(), &a)?,
            Item::State(s) => self.json(topics::ROBOT, now_us(), &s)?,
        }
        Ok(())
    }

    fn recognized(&mut self, r: Recognized) -> Result<(), String> {
        let at = r.captured_at_us;
        let crop = r.face.map(|b| [b.x, b.y, b.w, b.h]);
        let face = FaceInfo {
            frame: r.frame,
            found: r.face.is_some(),
            crop,
            score: r.detection.map(|d| d.face.score),
            eyes: r.detection.map(|d| {
                let ((lx, ly), (rx, ry)) = d.eyes();
                [[lx, ly], [rx, ry]]
            }),
        };
        self.json(topics::FACE, at, &face)?;
        let mut label = None;
        if let Some(p) = &r.probabilities {
            let best = argmax(p);
            let top = self.classes.get(best).cloned().unwrap_or_default();
            label = Some(format!("{top} {:.2}", p.get(best).copied().unwrap_or(0.0)));
            let classes = self.classes.iter().cloned().zip(p.iter().copied()).collect();
            let probs = topics::Probabilities { frame: r.frame, calibrating: r.calibrating, top, classes };
            self.json(topics::PROBABILITIES, at, &probs)?;
        }
        self.json(topics::ANNOTATIONS, at, &topics::annotations(Time::from_us(at), crop, label))?;
        for e in &r.events {
            let info = match e {
                Event::Gesture { gesture, command, probability, .. } => EventInfo {
                    frame: r.frame,
                    kind: "gesture".into(),
                    gesture: Some(gesture.clone()),
                    probability: Some(*probability),
                    command: command.map(|c| c.to_string()),
                },
                Event::FaceLost { .. } => bare(r.frame, "face_lost", Some("STOP")),
                Event::FaceBack { .. } => bare(r.frame, "face_back", None),
                Event::EmergencyStop { .. } => bare(r.frame, "emergency_stop", Some("STOP")),
            };
            self.json(topics::EVENTS, at, &info)?;
        }
        Ok(())
    }

    fn json<T: serde::Serialize>(&mut self, topic: &'static str, at_us: u64, msg: &T) -> Result<(), String> {
        let data = serde_json::to_vec(msg).map_err(|e| e.to_string())?;
        let channel_id = self.channels[topic];
        let sequence = self.sequence.entry(channel_id).or_default();
        *sequence += 1;
        let t = at_us.saturating_mul(1_000);
        let header = MessageHeader { channel_id, sequence: *sequence, log_time: t, publish_time: t };
        self.out.write_to_known_channel(&header, &data).map_err(|e| e.to_string())?;
        self.stats.messages += 1;
        Ok(())
    }
}

fn bare(frame: u64, kind: &str, command: Option<&str>) -> EventInfo {
    EventInfo { frame, kind: kind.into(), gesture: None, probability: None, command: command.map(str::to_string) }
}

/// The frame as PNG (fast compression: the writer keeps up at 30 FPS) or JPEG.
fn encode(f: &Frame, format: ImageFormat) -> Result<(Vec<u8>, &'static str), String> {
    let mut buf = Vec::new();
    let (w, h) = (f.width as u32, f.height as u32);
    let color = image::ExtendedColorType::Rgb8;
    let r = match format {
        ImageFormat::Png => image::codecs::png::PngEncoder::new_with_quality(
            &mut buf,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        )
        .write_image(&f.rgb, w, h, color),
        ImageFormat::Jpeg => {
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 90).write_image(&f.rgb, w, h, color)
        }
    };
    r.map_err(|e| format!("frame {}: {e}", f.index))?;
    Ok((buf, if format == ImageFormat::Png { "png" } else { "jpeg" }))
}
