//! Per-client sessions on a robot: each `(client, seq)` is applied at most once.

use std::collections::{BTreeMap, HashMap};

use crate::command::{Command, CommandKind};

/// How many recent seqs a session remembers; older ones are rejected as too old.
pub const WINDOW: u64 = 4096;
/// How many client sessions a robot keeps; past it, those silent longest go first.
pub const MAX_SESSIONS: usize = 1024;
/// A session silent this long may be forgotten (a client re-sends for 2 s at most, a `STOP`
/// longer, but applying a `STOP` twice is harmless).
pub const SESSION_TTL_US: u64 = 60_000_000;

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
    /// When it last judged a command, µs.
    last_us: u64,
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
        // A new client: forget the long-silent ones first (a client killed mid-stream never
        // says goodbye), so the table follows the clients alive, not all there ever were.
        if !self.by_client.contains_key(client) {
            self.prune(now_us);
        }
        let s = self.by_client.entry(client.to_string()).or_default();
        s.last_us = now_us;
        if let Some(&done) = s.seen.get(&seq) {
            return done.map_or(Verdict::InFlight, Verdict::Duplicate);
        }
        // A STOP is never too old nor stale: halting twice is harmless, not halting is not.
        if let Some(h) = s.highest
            && command.kind() != CommandKind::Safety
        {
            if h.saturating_sub(seq) >= WINDOW {
                return Verdict::Reject(format!("seq {seq} is too old (newest is {h})"));
            }
            // A motion set-point overtaken by a newer command is stale intent.
            if seq < h && command.kind() == CommandKind::Motion {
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

    /// Forgets sessions silent for [`SESSION_TTL_US`], then, while still full, the one silent
    /// longest (O(sessions), once per new client).
    fn prune(&mut self, now_us: u64) {
        self.by_client.retain(|_, s| now_us.saturating_sub(s.last_us) < SESSION_TTL_US);
        while self.by_client.len() >= MAX_SESSIONS {
            let Some(oldest) = self.by_client.iter().min_by_key(|(_, s)| s.last_us).map(|(k, _)| k.clone()) else {
                break;
            };
            self.by_client.remove(&oldest);
        }
    }

    /// How many client sessions are kept.
    pub fn len(&self) -> usize {
        self.by_client.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.by_client.is_empty()
    }

    /// What is known of `(client, seq)` without judging it: `Some(Some(t))` applied at `t`,
    /// `Some(None)` still executing, `None` new (or forgotten).
    pub fn seen(&self, client: &str, seq: u64) -> Option<Option<u64>> {
        self.by_client.get(client)?.seen.get(&seq).copied()
    }

    /// Forgets `(client, seq)`, judged but never run (the queue to the robot was full), so that
    /// a re-send is judged anew.
    pub fn forget(&mut self, client: &str, seq: u64) {
        if let Some(s) = self.by_client.get_mut(client) {
            s.seen.remove(&seq);
        }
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

    #[test]
    fn a_stop_overtaken_by_a_newer_command_is_still_applied_once() {
        let mut s = Sessions::default();
        assert_eq!(s.judge("c", 10, Command::TurnLeft, 0), Verdict::Apply);
        // Late (seq 9 < 10) and even far too old: a STOP applies all the same.
        assert_eq!(s.judge("c", 9, Command::Stop, 0), Verdict::Apply);
        assert_eq!(s.judge("c", 9, Command::Stop, 0), Verdict::InFlight);
        s.executed("c", 9, 5);
        assert_eq!(s.judge("c", 9, Command::Stop, 0), Verdict::Duplicate(5));
        assert_eq!(s.judge("c", 20_000, Command::Arm, 0), Verdict::Apply);
        assert_eq!(s.judge("c", 3, Command::Stop, 0), Verdict::Apply);
        // A late FWD stays stale.
        assert!(matches!(s.judge("c", 19_999, Command::Forward, 0), Verdict::Reject(_)));
    }

    #[test]
    fn the_table_of_sessions_stays_bounded() {
        let mut s = Sessions::default();
        for i in 0..(MAX_SESSIONS as u64 * 3) {
            assert_eq!(s.judge(&format!("c{i}"), 1, Command::Arm, i), Verdict::Apply);
            assert!(s.len() <= MAX_SESSIONS);
        }
        // The newest are kept.
        let last = format!("c{}", MAX_SESSIONS as u64 * 3 - 1);
        assert_eq!(s.judge(&last, 1, Command::Arm, 0), Verdict::InFlight);
    }

    #[test]
    fn sessions_silent_for_a_minute_are_forgotten_when_a_new_client_comes() {
        let mut s = Sessions::default();
        assert_eq!(s.judge("old", 1, Command::Arm, 0), Verdict::Apply);
        assert_eq!(s.judge("recent", 1, Command::Arm, SESSION_TTL_US / 2), Verdict::Apply);
        assert_eq!(s.judge("new", 1, Command::Arm, SESSION_TTL_US + 1), Verdict::Apply);
        assert_eq!(s.len(), 2, "`old` is gone, `recent` and `new` stay");
        assert_eq!(s.seen("old", 1), None);
    }

    #[test]
    fn seqs_near_the_top_of_u64_neither_panic_nor_wrap() {
        let mut s = Sessions::default();
        assert_eq!(s.judge("c", u64::MAX - 1, Command::Arm, 0), Verdict::Apply);
        assert_eq!(s.judge("c", u64::MAX, Command::Arm, 0), Verdict::Apply);
        assert!(matches!(s.judge("c", u64::MAX - 2, Command::Forward, 0), Verdict::Reject(_)));
        assert_eq!(s.judge("c", u64::MAX - 3, Command::Pick, 0), Verdict::Apply);
    }
}
