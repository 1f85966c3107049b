//! Protocol errors: each becomes an `error` reply with a code and a message naming the problem.

use crate::message::{ErrorMsg, Message};

/// What can be wrong with what a peer sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// The bytes are not JSON (or not UTF-8).
    #[error("not JSON: {0}")]
    NotJson(String),
    /// JSON, but not a message we know the shape of.
    #[error("bad {}message: {detail}", kind.as_deref().map(|k| format!("`{k}` ")).unwrap_or_default())]
    BadMessage {
        /// The message's `type`, if it had one.
        kind: Option<String>,
        /// What serde (or we) said.
        detail: String,
        /// Its `seq`, if readable.
        seq: Option<u64>,
    },
    /// A `type` we do not speak.
    #[error("unknown message type `{0}`")]
    UnknownType(String),
    /// A command outside the vocabulary.
    #[error("unknown command `{command}` (known: FWD BWD IS LT RT ARM DIS PCK DRP RC STOP)")]
    UnknownCommand {
        /// What was sent.
        command: String,
        /// The message's seq.
        seq: Option<u64>,
    },
    /// A frame over the size limit.
    #[error("frame of {size} bytes exceeds the {limit}-byte limit")]
    Oversize {
        /// Bytes seen (at least).
        size: usize,
        /// The limit.
        limit: usize,
    },
}

impl ProtocolError {
    /// The `error` message's `code`.
    pub fn code(&self) -> &'static str {
        match self {
            ProtocolError::NotJson(_) => "not_json",
            ProtocolError::BadMessage { .. } => "bad_message",
            ProtocolError::UnknownType(_) => "unknown_type",
            ProtocolError::UnknownCommand { .. } => "unknown_command",
            ProtocolError::Oversize { .. } => "oversize",
        }
    }

    /// The offending message's seq, if known.
    pub fn seq(&self) -> Option<u64> {
        match self {
            ProtocolError::BadMessage { seq, .. } | ProtocolError::UnknownCommand { seq, .. } => *seq,
            _ => None,
        }
    }

    /// The `error` reply.
    pub fn to_message(&self) -> Message {
        Message::Error(ErrorMsg { code: self.code().into(), message: self.to_string(), seq: self.seq() })
    }
}

/// An `error` message from a code and text.
pub fn error_message(code: &str, message: impl Into<String>, seq: Option<u64>) -> Message {
    Message::Error(ErrorMsg { code: code.into(), message: message.into(), seq })
}
