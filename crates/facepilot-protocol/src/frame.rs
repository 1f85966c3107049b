//! Framing: newline-delimited JSON over TCP (≤ 64 KiB a line), one message per UDP datagram
//! (≤ 1200 bytes). Framing is checked before parsing; an incomplete line is not an error.

use bytes::{Buf, BytesMut};

use crate::error::ProtocolError;
use crate::message::Message;

/// Largest TCP line, newline excluded.
pub const MAX_LINE: usize = 64 * 1024;
/// Largest UDP datagram we send or accept.
pub const MAX_DATAGRAM: usize = 1200;

/// What the next complete frame in a buffer is.
#[derive(Debug, PartialEq)]
pub enum Frame {
    /// A message.
    Message(Message),
    /// A line that is not a valid message; the connection goes on.
    Bad(ProtocolError),
    /// A line over [`MAX_LINE`]; the connection must close.
    Oversize(ProtocolError),
}

/// Takes the next frame out of `buf`, or `None` while the line is incomplete.
/// Blank lines are skipped; a trailing `\r` is tolerated.
pub fn next_frame(buf: &mut BytesMut) -> Option<Frame> {
    loop {
        let Some(pos) = buf.iter().position(|&b| b == b'\n') else {
            // No newline yet: incomplete, unless it is already too long to ever fit.
            if buf.len() > MAX_LINE {
                let size = buf.len();
                buf.clear();
                return Some(Frame::Oversize(ProtocolError::Oversize { size, limit: MAX_LINE }));
            }
            return None;
        };
        let line = buf.split_to(pos);
        buf.advance(1);
        if line.len() > MAX_LINE {
            return Some(Frame::Oversize(ProtocolError::Oversize { size: line.len(), limit: MAX_LINE }));
        }
        let line = line.strip_suffix(b"\r").unwrap_or(&line);
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        return Some(match std::str::from_utf8(line) {
            Err(e) => Frame::Bad(ProtocolError::NotJson(format!("not UTF-8: {e}"))),
            Ok(text) => match Message::parse(text) {
                Ok(m) => Frame::Message(m),
                Err(e) => Frame::Bad(e),
            },
        });
    }
}

/// Parses one UDP datagram.
pub fn parse_datagram(data: &[u8]) -> Result<Message, ProtocolError> {
    if data.len() > MAX_DATAGRAM {
        return Err(ProtocolError::Oversize { size: data.len(), limit: MAX_DATAGRAM });
    }
    let text = std::str::from_utf8(data).map_err(|e| ProtocolError::NotJson(format!("not UTF-8: {e}")))?;
    Message::parse(text.trim_end())
}

/// A message as one TCP line, newline included.
pub fn encode_line(m: &Message) -> Vec<u8> {
    let mut v = m.to_json().into_bytes();
    v.push(b'\n');
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buf(s: &[u8]) -> BytesMut {
        BytesMut::from(s)
    }

    #[test]
    fn lines_split_and_incomplete_waits() {
        let mut b = buf(b"{\"type\":\"subscribe\"}\n\n{\"type\":\"rob");
        assert!(matches!(next_frame(&mut b), Some(Frame::Message(Message::Subscribe(_)))));
        assert_eq!(next_frame(&mut b), None);
        b.extend_from_slice(b"ots\"}\r\n");
        assert!(matches!(next_frame(&mut b), Some(Frame::Message(Message::Robots(_)))));
        assert!(b.is_empty());
    }

    #[test]
    fn bad_lines_are_reported_and_skipped() {
        let mut b = buf(b"garbage\n\xff\xfe\n{\"type\":\"subscribe\"}\n");
        assert!(matches!(next_frame(&mut b), Some(Frame::Bad(ProtocolError::NotJson(_)))));
        assert!(matches!(next_frame(&mut b), Some(Frame::Bad(ProtocolError::NotJson(_)))));
        assert!(matches!(next_frame(&mut b), Some(Frame::Message(_))));
    }

    #[test]
    fn oversize_is_detected_before_the_newline() {
        let mut b = BytesMut::from(&vec![b'a'; MAX_LINE + 1][..]);
        assert!(matches!(next_frame(&mut b), Some(Frame::Oversize(_))));
    }

    /// A cheap stand-in for the fuzzer in CI: random bytes never panic the decoder.
    #[test]
    fn random_bytes_never_panic() {
        let mut s = 0x1234_5678_9abc_def0u64;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let alphabet = b"{}[]\":,\n\\ 0123456789abcdefghijklmnopqrstuvwxyztype\xff";
        for _ in 0..2000 {
            let n = (rnd() % 200) as usize;
            let data: Vec<u8> = (0..n).map(|_| alphabet[(rnd() % alphabet.len() as u64) as usize]).collect();
            let mut b = BytesMut::from(&data[..]);
            while next_frame(&mut b).is_some() {}
            let _ = parse_datagram(&data);
        }
    }
}
