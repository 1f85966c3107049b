//! Arbitrary bytes as a whole server session (hello, commands, heartbeats, subscribe, robots,
//! bad lines, closes and new connections) through the server's own message handling and its
//! exactly-once sessions: none may panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| facepilot_protocol::server::fuzz_session(data));
