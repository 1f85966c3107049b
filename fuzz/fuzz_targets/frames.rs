//! Arbitrary bytes through the TCP frame decoder (fed in two arbitrary chunks), the message
//! parser, the UDP datagram parser and the fragment reassembler: none may panic.
#![no_main]

use bytes::BytesMut;
use facepilot_protocol::fragment::Reassembler;
use facepilot_protocol::frame::{next_frame, parse_datagram};
use facepilot_protocol::message::Message;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let mut buf = BytesMut::from(&data[..split]);
    while next_frame(&mut buf).is_some() {}
    buf.extend_from_slice(&data[split..]);
    while next_frame(&mut buf).is_some() {}
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Message::parse(text);
    }
    if let Ok(Message::Fragment(f)) = parse_datagram(data) {
        let mut r = Reassembler::new(std::time::Duration::from_secs(1));
        let _ = r.push(0u8, f, std::time::Instant::now());
    }
});
