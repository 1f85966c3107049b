//! The wire messages of DESIGN §5: JSON objects tagged by `"type"`, times in µs since the epoch.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::command::Command;
use crate::error::ProtocolError;

/// The protocol version `hello` must carry.
pub const PROTOCOL_VERSION: u32 = 1;

/// `hello {client, robot, protocol: 1}`: the first message of a client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// The client's name; sessions (and duplicate detection) are keyed by it.
    pub client: String,
    /// The robot this connection drives.
    pub robot: String,
    /// Must be [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// The server's token, when it requires one (any non-loopback bind).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    /// The client accepts compressed UDP fragments.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub compress: bool,
}

/// `welcome {robot, session, server_time_us}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    /// The robot.
    pub robot: String,
    /// This connection's session number (per server, increasing).
    pub session: u64,
    /// Server time at the welcome.
    pub server_time_us: u64,
    /// Both ends compress large UDP payloads.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub compress: bool,
    /// Another live connection to this robot already uses this client name: the two share one
    /// session, so each one's motion commands can be refused as stale after the other's.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub name_in_use: bool,
}

/// `command {client, robot, seq, command, sent_at_us, gesture?, confidence?}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandMsg {
    /// Sender.
    pub client: String,
    /// Target robot.
    pub robot: String,
    /// Increases per client; `(client, seq)` is applied at most once.
    pub seq: u64,
    /// What to do.
    pub command: Command,
    /// Client time at sending.
    pub sent_at_us: u64,
    /// The gesture that caused it, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gesture: Option<String>,
    /// The recognizer's confidence in that gesture.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f32>,
    /// Capture time of the frame the gesture was recognised in (latency accounting).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub captured_at_us: Option<u64>,
}

/// What became of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AckStatus {
    /// Applied now.
    Executed,
    /// This `(client, seq)` was applied before; not applied again.
    Duplicate,
    /// Not applied; `reason` says why.
    Rejected,
}

/// A pose in the arena plane: metres and radians (yaw counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub yaw: f32,
}

/// `state {robot, pose, speed_level, armed, stopped, holding, camera_yaw, t_us}`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    /// The robot.
    pub robot: String,
    /// Where it is.
    pub pose: Pose,
    /// 1–3.
    pub speed_level: u8,
    /// Motors enabled.
    pub armed: bool,
    /// `DIS` latched (cleared only by `ARM`).
    pub stopped: bool,
    /// The held object's name, if any.
    pub holding: Option<String>,
    /// Camera yaw relative to the body, radians.
    pub camera_yaw: f32,
    /// Time of this state (server clock, µs since epoch).
    pub t_us: u64,
    /// The last command executed, if any (for displays).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_command: Option<Command>,
    /// Course progress, where a course runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub course: Option<CourseProgress>,
}

/// Where a robot is on a timed course.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CourseProgress {
    /// The course's name.
    pub name: String,
    /// Gates passed so far.
    pub gates_passed: usize,
    /// Gates in all.
    pub gates_total: usize,
    /// The pick-and-place task is done.
    pub delivered: bool,
    /// Seconds since the lap started (robot first armed and moving), if started.
    pub lap_time_s: Option<f64>,
    /// The lap is complete.
    pub finished: bool,
}

/// `ack {client, seq, status, reason?, received_at_us, executed_at_us, state}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    /// The command's sender.
    pub client: String,
    /// The command's seq.
    pub seq: u64,
    /// What became of it.
    pub status: AckStatus,
    /// Why, when rejected (or what the duplicate was).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Server time the command arrived.
    pub received_at_us: u64,
    /// Server time it took effect (for duplicates: of the original; rejected: when judged).
    pub executed_at_us: u64,
    /// The robot's state after it.
    pub state: RobotState,
}

/// `heartbeat {client, seq, sent_at_us}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Heartbeat {
    /// Sender.
    pub client: String,
    /// Heartbeat counter.
    pub seq: u64,
    /// Client time.
    pub sent_at_us: u64,
    /// When the client's control loop last ran (its last processed frame), client time. The
    /// robot's watchdog counts from it, so a loop that stalls while its socket lives on still
    /// halts the robot; absent (older clients), the heartbeat itself shows life.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alive_at_us: Option<u64>,
}

/// `heartbeat_ack {seq, server_time_us}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeartbeatAck {
    /// The heartbeat's seq.
    pub seq: u64,
    /// Server time.
    pub server_time_us: u64,
}

/// One robot's ports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotPort {
    /// The robot.
    pub robot: String,
    /// Its TCP port.
    pub tcp: u16,
    /// Its UDP port, when UDP is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub udp: Option<u16>,
}

/// `robots {}` asks for the robot → port map; the reply carries `robots: [...]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Robots {
    /// Absent in the request.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<Vec<RobotPort>>,
}

/// `error {code, message, seq?}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorMsg {
    /// Machine-readable: `not_json`, `bad_message`, `unknown_type`, `unknown_command`,
    /// `oversize`, `unauthorized`, `no_hello`, `wrong_robot`, `protocol_version`, `fragment`.
    pub code: String,
    /// What was wrong, for people.
    pub message: String,
    /// The offending command's seq, if it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
}

/// One piece of a UDP message too large for a datagram (base64 of the, maybe deflated, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fragment {
    /// The message's id, per sender.
    pub id: u64,
    /// 0-based index of this piece.
    pub index: u32,
    /// Pieces in all.
    pub count: u32,
    /// The payload slice, base64.
    pub data: String,
    /// The whole payload is deflated.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub compressed: bool,
}

/// `subscribe {}`: push `state` at 10 Hz on this connection.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Subscribe {}

/// Any message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Message {
    /// Client → server, first.
    Hello(Hello),
    /// Server → client, the answer to `hello`.
    Welcome(Welcome),
    /// Client → server.
    Command(CommandMsg),
    /// Server → client.
    Ack(Ack),
    /// Client → server, every 100 ms.
    Heartbeat(Heartbeat),
    /// Server → client.
    HeartbeatAck(HeartbeatAck),
    /// Server → subscribed client, 10 Hz.
    State(RobotState),
    /// Client → server.
    Subscribe(Subscribe),
    /// Both ways: request and reply.
    Robots(Robots),
    /// Server → client.
    Error(ErrorMsg),
    /// UDP only: a piece of a large message.
    Fragment(Fragment),
}

const TYPES: [&str; 11] = [
    "hello",
    "welcome",
    "command",
    "ack",
    "heartbeat",
    "heartbeat_ack",
    "state",
    "subscribe",
    "robots",
    "error",
    "fragment",
];

impl Message {
    /// The `type` tag.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Hello(_) => "hello",
            Message::Welcome(_) => "welcome",
            Message::Command(_) => "command",
            Message::Ack(_) => "ack",
            Message::Heartbeat(_) => "heartbeat",
            Message::HeartbeatAck(_) => "heartbeat_ack",
            Message::State(_) => "state",
            Message::Subscribe(_) => "subscribe",
            Message::Robots(_) => "robots",
            Message::Error(_) => "error",
            Message::Fragment(_) => "fragment",
        }
    }

    /// Parses one message, with an error that names what is wrong: not JSON, not an object,
    /// no or unknown `type`, an unknown command, or a missing/mistyped field.
    pub fn parse(text: &str) -> Result<Message, ProtocolError> {
        let value: Value = serde_json::from_str(text).map_err(|e| ProtocolError::NotJson(e.to_string()))?;
        let obj = value.as_object().ok_or_else(|| ProtocolError::BadMessage {
            kind: None,
            detail: format!("expected a JSON object, got {}", json_kind(&value)),
            seq: None,
        })?;
        let seq = obj.get("seq").and_then(Value::as_u64);
        let kind = match obj.get("type") {
            Some(Value::String(t)) => t.clone(),
            Some(other) => {
                return Err(ProtocolError::BadMessage {
                    kind: None,
                    detail: format!("`type` must be a string, got {}", json_kind(other)),
                    seq,
                });
            }
            None => {
                return Err(ProtocolError::BadMessage { kind: None, detail: "missing `type`".into(), seq });
            }
        };
        if !TYPES.contains(&kind.as_str()) {
            return Err(ProtocolError::UnknownType(kind));
        }
        if kind == "command"
            && let Some(Value::String(c)) = obj.get("command")
            && c.parse::<Command>().is_err()
        {
            return Err(ProtocolError::UnknownCommand { command: c.clone(), seq });
        }
        serde_json::from_value(value).map_err(|e| ProtocolError::BadMessage {
            kind: Some(kind),
            detail: e.to_string(),
            seq,
        })
    }

    /// One line of JSON (no newline).
    pub fn to_json(&self) -> String {
        // Serialising these plain structs cannot fail (no maps with non-string keys).
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!("{{\"type\":\"error\",\"code\":\"internal\",\"message\":\"{e}\"}}"))
    }
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_design_examples_parse() {
        let m = Message::parse(r#"{"type":"hello","client":"c1","robot":"r0","protocol":1}"#).unwrap();
        assert!(matches!(m, Message::Hello(ref h) if h.client == "c1" && h.robot == "r0"));
        let m = Message::parse(
            r#"{"type":"command","client":"c1","robot":"r0","seq":7,"command":"FWD","sent_at_us":1,"gesture":"smile","confidence":0.97}"#,
        )
        .unwrap();
        assert!(matches!(m, Message::Command(ref c) if c.seq == 7 && c.command == Command::Forward));
        assert!(matches!(Message::parse(r#"{"type":"robots"}"#).unwrap(), Message::Robots(Robots { robots: None })));
        assert!(matches!(Message::parse(r#"{"type":"subscribe"}"#).unwrap(), Message::Subscribe(_)));
    }

    #[test]
    fn every_kind_of_bad_message_names_its_problem() {
        let cases = [
            ("{not json", "not_json"),
            ("[1,2]", "bad_message"),
            (r#"{"client":"x"}"#, "bad_message"),
            (r#"{"type":"teleport"}"#, "unknown_type"),
            (
                r#"{"type":"command","client":"c","robot":"r","seq":1,"command":"JUMP","sent_at_us":0}"#,
                "unknown_command",
            ),
            (
                r#"{"type":"command","client":"c","robot":"r","seq":"one","command":"FWD","sent_at_us":0}"#,
                "bad_message",
            ),
            (r#"{"type":"hello","client":"c","protocol":1}"#, "bad_message"),
        ];
        for (text, code) in cases {
            let e = Message::parse(text).unwrap_err();
            assert_eq!(e.code(), code, "{text}: {e}");
        }
        let e = Message::parse(r#"{"type":"hello","client":"c","protocol":1}"#).unwrap_err();
        assert!(e.to_string().contains("robot"), "{e}");
        let e =
            Message::parse(r#"{"type":"command","client":"c","robot":"r","seq":3,"command":"JUMP","sent_at_us":0}"#)
                .unwrap_err();
        assert_eq!(e.seq(), Some(3));
    }

    #[test]
    fn messages_round_trip() {
        let m = Message::Ack(Ack {
            client: "c".into(),
            seq: 2,
            status: AckStatus::Duplicate,
            reason: None,
            received_at_us: 5,
            executed_at_us: 6,
            state: RobotState::default(),
        });
        assert_eq!(Message::parse(&m.to_json()).unwrap(), m);
    }
}
