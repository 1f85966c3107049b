//! UDP messages larger than a datagram: numbered fragments, optional deflate, and reassembly
//! with a timeout that drops incomplete ones.

use std::collections::HashMap;
use std::hash::Hash;
use std::time::{Duration, Instant};

use base64::Engine;
use base64::engine::general_purpose::STANDARD as B64;

use crate::error::ProtocolError;
use crate::frame::MAX_DATAGRAM;
use crate::message::{Fragment, Message};

/// Payload bytes per fragment: base64 grows by 4/3 and the envelope takes ~120 bytes.
const CHUNK: usize = (MAX_DATAGRAM - 160) / 4 * 3;
/// Most fragments one message may have (≈ 50 KB).
pub const MAX_FRAGMENTS: u32 = 64;
/// Most messages being reassembled at once, per reassembler.
const MAX_PARTIAL: usize = 256;

/// Splits messages into datagrams.
#[derive(Debug, Default)]
pub struct Fragmenter {
    next_id: u64,
    /// Deflate payloads that need fragmenting (both ends said so in `hello`/`welcome`).
    pub compress: bool,
}

impl Fragmenter {
    /// The datagrams that carry `m`: itself when it fits, else fragments.
    pub fn datagrams(&mut self, m: &Message) -> Vec<Vec<u8>> {
        let json = m.to_json().into_bytes();
        if json.len() <= MAX_DATAGRAM {
            return vec![json];
        }
        let payload = if self.compress { miniz_oxide::deflate::compress_to_vec(&json, 6) } else { json };
        self.next_id += 1;
        let chunks: Vec<&[u8]> = payload.chunks(CHUNK).collect();
        let count = chunks.len() as u32;
        chunks
            .iter()
            .enumerate()
            .map(|(i, c)| {
                Message::Fragment(Fragment {
                    id: self.next_id,
                    index: i as u32,
                    count,
                    data: B64.encode(c),
                    compressed: self.compress,
                })
                .to_json()
                .into_bytes()
            })
            .collect()
    }
}

struct Partial {
    count: u32,
    pieces: Vec<Option<Vec<u8>>>,
    received: u32,
    compressed: bool,
    started: Instant,
}

/// Reassembles fragments per sender `K`.
pub struct Reassembler<K> {
    partial: HashMap<(K, u64), Partial>,
    timeout: Duration,
    /// Incomplete messages dropped after the timeout, so far.
    pub expired: u64,
}

impl<K: Hash + Eq + Clone> Reassembler<K> {
    /// Drops a message whose fragments have not all arrived within `timeout`.
    pub fn new(timeout: Duration) -> Self {
        Self { partial: HashMap::new(), timeout, expired: 0 }
    }

    /// Adds a fragment; returns the message once all its pieces are in.
    pub fn push(&mut self, from: K, f: Fragment, now: Instant) -> Result<Option<Message>, ProtocolError> {
        self.expire(now);
        let bad = |detail: String| ProtocolError::BadMessage { kind: Some("fragment".into()), detail, seq: None };
        if f.count == 0 || f.count > MAX_FRAGMENTS || f.index >= f.count {
            return Err(bad(format!("fragment {}/{} out of range (at most {MAX_FRAGMENTS})", f.index, f.count)));
        }
        let data = B64.decode(f.data.as_bytes()).map_err(|e| bad(format!("data is not base64: {e}")))?;
        if self.partial.len() >= MAX_PARTIAL && !self.partial.contains_key(&(from.clone(), f.id)) {
            return Err(bad("too many incomplete messages".into()));
        }
        let p = self.partial.entry((from.clone(), f.id)).or_insert_with(|| Partial {
            count: f.count,
            pieces: vec![None; f.count as usize],
            received: 0,
            compressed: f.compressed,
            started: now,
        });
        if p.count != f.count {
            return Err(bad(format!("fragment count changed from {} to {}", p.count, f.count)));
        }
        let slot = &mut p.pieces[f.index as usize];
        if slot.is_none() {
            *slot = Some(data);
            p.received += 1;
        }
        if p.received < p.count {
            return Ok(None);
        }
        let Some(p) = self.partial.remove(&(from, f.id)) else {
            return Ok(None);
        };
        let payload: Vec<u8> = p.pieces.into_iter().flatten().flatten().collect();
        let json = if p.compressed {
            miniz_oxide::inflate::decompress_to_vec_with_limit(&payload, 1 << 20)
                .map_err(|e| bad(format!("cannot inflate: {e:?}")))?
        } else {
            payload
        };
        let text = std::str::from_utf8(&json).map_err(|e| ProtocolError::NotJson(format!("not UTF-8: {e}")))?;
        Message::parse(text).map(Some)
    }

    /// Drops incomplete messages older than the timeout; returns how many.
    pub fn expire(&mut self, now: Instant) -> usize {
        let before = self.partial.len();
        let timeout = self.timeout;
        self.partial.retain(|_, p| now.duration_since(p.started) < timeout);
        let n = before - self.partial.len();
        self.expired += n as u64;
        n
    }

    /// Messages still incomplete.
    pub fn pending(&self) -> usize {
        self.partial.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{RobotPort, Robots};

    fn big() -> Message {
        Message::Robots(Robots {
            robots: Some(
                (0..200)
                    .map(|i| RobotPort { robot: format!("robot-{i}"), tcp: 4000 + i, udp: Some(5000 + i) })
                    .collect(),
            ),
        })
    }

    #[test]
    fn large_messages_fragment_and_reassemble_in_any_order() {
        for compress in [false, true] {
            let mut f = Fragmenter { compress, ..Default::default() };
            let mut grams = f.datagrams(&big());
            assert!(grams.len() > 1);
            assert!(grams.iter().all(|g| g.len() <= MAX_DATAGRAM));
            grams.reverse();
            let mut r = Reassembler::new(Duration::from_secs(1));
            let now = Instant::now();
            let mut out = None;
            for g in grams {
                let Message::Fragment(fr) = crate::frame::parse_datagram(&g).unwrap() else { panic!() };
                if let Some(m) = r.push("peer", fr, now).unwrap() {
                    out = Some(m);
                }
            }
            assert_eq!(out, Some(big()));
        }
    }

    #[test]
    fn compression_means_fewer_datagrams() {
        let plain = Fragmenter::default().datagrams(&big()).len();
        let packed = Fragmenter { compress: true, ..Default::default() }.datagrams(&big()).len();
        assert!(packed < plain, "{packed} vs {plain}");
    }

    #[test]
    fn incomplete_messages_expire() {
        let mut f = Fragmenter::default();
        let grams = f.datagrams(&big());
        let mut r = Reassembler::new(Duration::from_millis(100));
        let t0 = Instant::now();
        let Message::Fragment(fr) = crate::frame::parse_datagram(&grams[0]).unwrap() else { panic!() };
        assert_eq!(r.push(1u8, fr, t0).unwrap(), None);
        assert_eq!(r.pending(), 1);
        assert_eq!(r.expire(t0 + Duration::from_millis(150)), 1);
        assert_eq!(r.pending(), 0);
    }
}
