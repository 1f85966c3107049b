//! Per-client sessions on a robot: each `(client, seq)` is applied at most once.

use std::collections::{BTreeMap, HashMap};

use crate::command::Command;

/// How many recent seqs a session remembers; older ones are rejected as too old.
pub const WINDOW: u64 = 4096;

/// The verdict on an incoming command.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// New: apply it.
    Apply,
    /// Seen before and finished; the original's execution time.
    Duplicate(u64),
    /// Seen before and still executing: its own ack is on the way, so this gets none.
    InFlight,
    /// Not applied: why.
    Reject(String),
}

#[derive(Debug, Default)]
struct Session {
    /// Highest seq seen.
    highest: Option<u64>,
    /// Recent seqs → execution time (None while in flight or rejected).
    seen: BTreeMap<u64, Option<u64>>,
}

/// Sessions by client name; they survive disconnects, so a re-sent command after a
/// reconnect is still recognised.
#[derive(Debug, Default)]
pub struct Sessions {
    by_client: HashMap<String, Session>,
}

impl Sessions {
    /// Judges `(client, seq)` carrying `command`, and records it if it is to be applied.
    pub fn judge(&mut self, client: &str, seq: u64, command: Command, now_us: u64) -> Verdict {
        let s = self.by_client.entry(client.to_string()).or_default();
        if let Some(&done) = s.seen.get(&seq) {
            return done.map_or(Verdict::InFlight, Verdict::Duplicate);
        }
        if let Some(h) = s.highest {
            if seq + WINDOW <= h {
                return Verdict::Reject(format!("seq {seq} is too old (newest is {h})"));
            }
            // A motion set-point overtaken by a newer command is stale intent.
            if seq < h && !command.is_discrete() {
                s.seen.insert(seq, Some(now_us));
                return Verdict::Reject(format!("stale motion set-point: seq {seq} arrived after seq {h}"));
            }
        }
        s.seen.insert(seq, None);
        s.highest = Some(s.highest.map_or(seq, |h| h.max(seq)));
        let floor = s.highest.unwrap_or(0).saturating_sub(WINDOW);
        while s.seen.first_key_value().is_some_and(|(&k, _)| k < floor) {
            s.seen.pop_first();
        }
        Verdict::Apply
    }

    /// Records when an applied command took effect (or was judged), for later duplicate acks.
    pub fn executed(&mut self, client: &str, seq: u64, executed_at_us: u64) {
        if let Some(s) = self.by_client.get_mut(client)
            && let Some(slot) = s.seen.get_mut(&seq)
        {
            *slot = Some(executed_at_us);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_seq_applies_once_in_any_order() {
        let mut s = Sessions::default();
        assert_eq!(s.judge("c", 2, Command::Arm, 0), Verdict::Apply);
        s.executed("c", 2, 100);
        assert_eq!(s.judge("c", 2, Command::Arm, 0), Verdict::Duplicate(100));
        assert_eq!(s.judge("c", 1, Command::TurnLeft, 0), Verdict::Apply); // late but discrete
        assert_eq!(s.judge("c", 1, Command::TurnLeft, 0), Verdict::InFlight);
        assert!(matches!(s.judge("c", 0, Command::Forward, 0), Verdict::Reject(_))); // late motion
        assert_eq!(s.judge("other", 2, Command::Arm, 0), Verdict::Apply); // per client
    }

    #[test]
    fn very_old_seqs_are_rejected() {
        let mut s = Sessions::default();
        assert_eq!(s.judge("c", 10_000, Command::Arm, 0), Verdict::Apply);
        assert!(matches!(s.judge("c", 1, Command::Arm, 0), Verdict::Reject(_)));
    }
}
