//! Arbitrary bytes as the files facepilot reads from users: a `.npy` clip, a recording, a
//! bindings profile (TOML). Each is an error or a value, never a panic, a hang or an
//! allocation the input's size does not justify.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = facepilot_gestures::NpyArray::parse(data);
    if let Ok(mut r) = facepilot_data::recording::RecordingReader::new(data) {
        while let Ok(Some(_)) = r.next_frame() {}
    }
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(p) = facepilot_protocol::bindings::Profile::parse(text, "fuzz") {
            let _ = p.check();
            let _ = p.to_toml();
        }
    }
});
