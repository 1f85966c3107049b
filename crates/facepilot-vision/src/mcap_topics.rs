//! What a session recording holds (`--record FILE`, an MCAP file as ROS 2 and Foxglove write
//! them): one channel per kind of thing the loop saw or did, each message JSON with a JSON
//! schema, logged at its capture time. The camera frames and the face box use Foxglove's own
//! schemas, so Foxglove's image panel shows them with no set-up; the rest are facepilot's.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// The camera frames: `foxglove.CompressedImage`, PNG (exact) or JPEG (`--record-jpeg`).
pub const CAMERA: &str = "/camera";
/// Per frame: its number, capture time and size (what a replay needs beside the pixels).
pub const FRAME: &str = "/camera/frame";
/// The tracked face's box and the top class over the image: `foxglove.ImageAnnotations`.
pub const ANNOTATIONS: &str = "/camera/annotations";
/// The synthetic actor's ground truth: the true face box and the gesture under way.
pub const ACTOR: &str = "/actor";
/// The recognizer's face: the crop box, the detector's score and eyes.
pub const FACE: &str = "/face";
/// Each frame's class probabilities (once the window is full).
pub const PROBABILITIES: &str = "/recognizer/probabilities";
/// Gesture events, face lost and back, the emergency stop.
pub const EVENTS: &str = "/events";
/// Commands sent to the robot.
pub const COMMANDS: &str = "/commands";
/// The robot's acks, with their round trip.
pub const ACKS: &str = "/acks";
/// The robot's state (pose, speed level, armed, holding, course).
pub const ROBOT: &str = "/robot/state";

/// The MCAP profile our files declare (none of ROS 2's: the messages are JSON).
pub const PROFILE: &str = "";
/// What a file's header names as the library that wrote it.
pub const LIBRARY: &str = concat!("facepilot ", env!("CARGO_PKG_VERSION"));

/// A time as Foxglove's schemas have it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds since the epoch.
    pub sec: u64,
    /// Nanoseconds in the second.
    pub nsec: u32,
}

impl Time {
    /// From µs since the epoch.
    pub fn from_us(us: u64) -> Self {
        Self { sec: us / 1_000_000, nsec: (us % 1_000_000) as u32 * 1_000 }
    }
}

/// `foxglove.CompressedImage`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Capture time.
    pub timestamp: Time,
    /// The camera's frame of reference.
    pub frame_id: String,
    /// The encoded image (base64 in JSON).
    #[serde(with = "base64_bytes")]
    pub data: Vec<u8>,
    /// `png` or `jpeg`.
    pub format: String,
}

/// `facepilot.Frame`: a camera frame's number, time and size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameInfo {
    /// Frame number from the start of the source.
    pub index: u64,
    /// Capture time, µs since the epoch (the source's own clock for `--fast` sources).
    pub captured_at_us: u64,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

/// `facepilot.ActorTruth`: what the synthetic actor really did in a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorTruth {
    /// The frame.
    pub frame: u64,
    /// The true face crop: centre x, centre y, side (pixels).
    pub face: [f32; 3],
    /// The gesture under way (class index), if any.
    pub performing: Option<usize>,
    /// Its name.
    pub gesture: Option<String>,
}

/// `facepilot.Face`: the face the recognizer used.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FaceInfo {
    /// The frame.
    pub frame: u64,
    /// Whether a face was tracked.
    pub found: bool,
    /// The model's crop: left, top, width, height (pixels).
    pub crop: Option<[f32; 4]>,
    /// The detector's score (absent with the true face box).
    pub score: Option<f32>,
    /// The eyes, image left first, `[x, y]` each.
    pub eyes: Option<[[f32; 2]; 2]>,
}

/// `facepilot.Probabilities`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Probabilities {
    /// The frame.
    pub frame: u64,
    /// Whether the user's calibration was under way (no gesture fires meanwhile).
    pub calibrating: bool,
    /// The most probable class.
    pub top: String,
    /// Each class's probability, by name.
    pub classes: BTreeMap<String, f32>,
}

/// `facepilot.Event`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventInfo {
    /// The frame that caused it.
    pub frame: u64,
    /// `gesture`, `face_lost`, `face_back` or `emergency_stop`.
    pub kind: String,
    /// The gesture (kind `gesture`).
    pub gesture: Option<String>,
    /// Its probability on the firing frame.
    pub probability: Option<f32>,
    /// The command the profile binds to it.
    pub command: Option<String>,
}

/// `facepilot.Command`: a command the loop sent.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CommandInfo {
    /// Its sequence number.
    pub seq: u64,
    /// The command.
    pub command: String,
    /// The gesture that fired it (absent for a face-lost or emergency `STOP`).
    pub gesture: Option<String>,
    /// The firing frame.
    pub frame: u64,
    /// Its capture time, µs.
    pub captured_at_us: u64,
    /// When it went to the link, µs.
    pub sent_at_us: u64,
    /// Capture → sent, ms.
    pub detection_delay_ms: f64,
}

/// `facepilot.Ack`: the robot's answer to a command.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AckInfo {
    /// The command's sequence number.
    pub seq: u64,
    /// The command.
    pub command: String,
    /// `executed`, `rejected`, …
    pub status: String,
    /// Why, when refused.
    pub reason: Option<String>,
    /// When the robot ran it (server clock), µs.
    pub executed_at_us: u64,
    /// Sent → ack, ms.
    pub round_trip_ms: f64,
}

/// The JSON schema of each topic's messages: `(topic, schema name, schema)`. The class names
/// make the probabilities' schema (a model folder's class list is data).
pub fn schemas(classes: &[String]) -> Vec<(&'static str, &'static str, Value)> {
    let time = json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}});
    let int = json!({"type": "integer"});
    let num = json!({"type": "number"});
    let opt = |t: &str| json!({"type": [t, "null"]});
    let color = json!({"type": "object", "properties": {
        "r": num, "g": num, "b": num, "a": num}});
    let point = json!({"type": "object", "properties": {"x": num, "y": num}});
    let class_props: serde_json::Map<String, Value> = classes.iter().map(|c| (c.clone(), num.clone())).collect();
    vec![
        (
            CAMERA,
            "foxglove.CompressedImage",
            json!({"title": "foxglove.CompressedImage", "type": "object", "properties": {
                "timestamp": time, "frame_id": {"type": "string"},
                "data": {"type": "string", "contentEncoding": "base64"},
                "format": {"type": "string"}}}),
        ),
        (
            FRAME,
            "facepilot.Frame",
            json!({"title": "facepilot.Frame", "type": "object", "properties": {
                "index": int, "captured_at_us": int, "width": int, "height": int}}),
        ),
        (
            ANNOTATIONS,
            "foxglove.ImageAnnotations",
            json!({"title": "foxglove.ImageAnnotations", "type": "object", "properties": {
                "circles": {"type": "array", "items": {"type": "object"}},
                "points": {"type": "array", "items": {"type": "object", "properties": {
                    "timestamp": time, "type": int,
                    "points": {"type": "array", "items": point},
                    "outline_color": color, "outline_colors": {"type": "array", "items": color},
                    "fill_color": color, "thickness": num}}},
                "texts": {"type": "array", "items": {"type": "object", "properties": {
                    "timestamp": time, "position": point, "text": {"type": "string"},
                    "font_size": num, "text_color": color, "background_color": color}}}}}),
        ),
        (
            ACTOR,
            "facepilot.ActorTruth",
            json!({"title": "facepilot.ActorTruth", "type": "object", "properties": {
                "frame": int, "face": {"type": "array", "items": num, "minItems": 3, "maxItems": 3},
                "performing": opt("integer"), "gesture": opt("string")}}),
        ),
        (
            FACE,
            "facepilot.Face",
            json!({"title": "facepilot.Face", "type": "object", "properties": {
                "frame": int, "found": {"type": "boolean"},
                "crop": {"type": ["array", "null"], "items": num},
                "score": opt("number"),
                "eyes": {"type": ["array", "null"], "items": {"type": "array", "items": num}}}}),
        ),
        (
            PROBABILITIES,
            "facepilot.Probabilities",
            json!({"title": "facepilot.Probabilities", "type": "object", "properties": {
                "frame": int, "calibrating": {"type": "boolean"}, "top": {"type": "string"},
                "classes": {"type": "object", "properties": class_props}}}),
        ),
        (
            EVENTS,
            "facepilot.Event",
            json!({"title": "facepilot.Event", "type": "object", "properties": {
                "frame": int,
                "kind": {"enum": ["gesture", "face_lost", "face_back", "emergency_stop"]},
                "gesture": opt("string"), "probability": opt("number"), "command": opt("string")}}),
        ),
        (
            COMMANDS,
            "facepilot.Command",
            json!({"title": "facepilot.Command", "type": "object", "properties": {
                "seq": int, "command": {"type": "string"}, "gesture": opt("string"), "frame": int,
                "captured_at_us": int, "sent_at_us": int, "detection_delay_ms": num}}),
        ),
        (
            ACKS,
            "facepilot.Ack",
            json!({"title": "facepilot.Ack", "type": "object", "properties": {
                "seq": int, "command": {"type": "string"}, "status": {"type": "string"},
                "reason": opt("string"), "executed_at_us": int, "round_trip_ms": num}}),
        ),
        (
            ROBOT,
            "facepilot.RobotState",
            json!({"title": "facepilot.RobotState", "type": "object", "properties": {
                "robot": {"type": "string"},
                "pose": {"type": "object", "properties": {"x": num, "y": num, "yaw": num}},
                "speed_level": int, "armed": {"type": "boolean"}, "stopped": {"type": "boolean"},
                "holding": opt("string"), "camera_yaw": num, "t_us": int,
                "last_command": {"type": "string"}, "course": {"type": "object"}}}),
        ),
    ]
}

/// `foxglove.ImageAnnotations` for one frame: the crop box as a green loop (red when the
/// detector's face was lost) and the top class with its probability above it.
pub fn annotations(t: Time, crop: Option<[f32; 4]>, label: Option<String>) -> Value {
    let green = json!({"r": 0.2, "g": 0.9, "b": 0.3, "a": 1.0});
    let clear = json!({"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0});
    let mut points = Vec::new();
    let mut texts = Vec::new();
    if let Some([x, y, w, h]) = crop {
        points.push(json!({
            "timestamp": t, "type": 2,
            "points": [{"x": x, "y": y}, {"x": x + w, "y": y}, {"x": x + w, "y": y + h}, {"x": x, "y": y + h}],
            "outline_color": green, "outline_colors": [], "fill_color": clear, "thickness": 2.0}));
        if let Some(text) = label {
            texts.push(json!({
                "timestamp": t, "position": {"x": x, "y": (y - 4.0).max(10.0)}, "text": text,
                "font_size": 12.0, "text_color": green,
                "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.6}}));
        }
    }
    json!({"circles": [], "points": points, "texts": texts})
}

/// Bytes as base64 text, the way Foxglove's JSON schemas carry them.
mod base64_bytes {
    use base64::Engine as _;
    use base64::engine::general_purpose::STANDARD;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&STANDARD.encode(bytes))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        STANDARD.decode(text.as_bytes()).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_survives_its_json_and_every_topic_has_a_schema() {
        let img = CompressedImage {
            timestamp: Time::from_us(1_700_000_000_123_456),
            frame_id: "camera".into(),
            data: vec![0, 1, 2, 250, 255],
            format: "png".into(),
        };
        let text = serde_json::to_string(&img).unwrap();
        assert!(text.contains("\"nsec\":123456000"), "{text}");
        let back: CompressedImage = serde_json::from_str(&text).unwrap();
        assert_eq!(back.data, img.data);
        let s = schemas(&["neutral".into(), "smile".into()]);
        let topics: Vec<&str> = s.iter().map(|(t, _, _)| *t).collect();
        for t in [CAMERA, FRAME, ANNOTATIONS, ACTOR, FACE, PROBABILITIES, EVENTS, COMMANDS, ACKS, ROBOT] {
            assert!(topics.contains(&t), "{t}");
        }
        let probs = &s.iter().find(|(t, _, _)| *t == PROBABILITIES).unwrap().2;
        assert!(probs["properties"]["classes"]["properties"]["smile"].is_object());
    }
}
