//! The recording format of `--record` and `replay:`: a magic line, then per frame a JSON header
//! line and its raw RGB bytes. The reader takes a file as untrusted input: a header is a short
//! line, a frame at most 16 M pixels, times only go forward and by less than a minute.

use std::io::{BufRead, Read, Write};

use serde::{Deserialize, Serialize};

/// The first line of a recording.
pub const MAGIC: &str = "facepilot-recording 1";
/// The longest header line a recording may have.
pub const MAX_HEADER: usize = 4096;
/// The most pixels a recorded frame may have (16 M: 4K is 8.3 M).
pub const MAX_PIXELS: usize = 16 << 20;
/// The longest gap between two recorded frames, µs.
pub const MAX_GAP_US: u64 = 60_000_000;

/// A recorded frame's header line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameHeader {
    /// Frame number from the start of the source.
    pub index: u64,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// µs after the first frame.
    pub t_us: u64,
    /// `[cx, cy, side]` of the true face crop, when known (synthetic sources).
    pub face: Option<[f32; 3]>,
    /// The synthetic actor's gesture under way, when known.
    pub performing: Option<usize>,
}

/// Writes a recording.
pub struct RecordingWriter<W: Write> {
    out: W,
}

impl<W: Write> RecordingWriter<W> {
    /// Starts a recording on `out` (writes the magic line).
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{MAGIC}")?;
        Ok(Self { out })
    }

    /// Appends a frame; `rgb` holds `width × height × 3` bytes.
    pub fn write(&mut self, header: &FrameHeader, rgb: &[u8]) -> std::io::Result<()> {
        let line = serde_json::to_string(header).map_err(std::io::Error::other)?;
        writeln!(self.out, "{line}")?;
        self.out.write_all(rgb)
    }

    /// Flushes what is buffered.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Reads a recording, frame by frame.
pub struct RecordingReader<R: BufRead> {
    input: R,
    frames: u64,
    last_t_us: u64,
}

impl<R: BufRead> RecordingReader<R> {
    /// Checks that `input` starts as a recording does.
    pub fn new(mut input: R) -> Result<Self, String> {
        let mut first = String::new();
        (&mut input).take(MAGIC.len() as u64 + 2).read_line(&mut first).map_err(|e| e.to_string())?;
        if first.trim_end() != MAGIC {
            return Err("not a facepilot recording".into());
        }
        Ok(Self { input, frames: 0, last_t_us: 0 })
    }

    /// The next frame's header and pixels; `None` at the end; `Err` naming the frame and what
    /// is wrong with it (a truncated file, an impossible size, a time that jumps).
    pub fn next_frame(&mut self) -> Result<Option<(FrameHeader, Vec<u8>)>, String> {
        let at = self.frames;
        let mut line = String::new();
        // A header is a short line: a file with none is not read whole into memory.
        let n =
            (&mut self.input).take(MAX_HEADER as u64).read_line(&mut line).map_err(|e| format!("frame {at}: {e}"))?;
        if n == 0 {
            return Ok(None);
        }
        if !line.ends_with('\n') && n >= MAX_HEADER {
            return Err(format!("frame {at}: header longer than {MAX_HEADER} bytes"));
        }
        let h: FrameHeader =
            serde_json::from_str(line.trim_end()).map_err(|e| format!("frame {at}: bad header: {e}"))?;
        let pixels = h.width.checked_mul(h.height).filter(|&p| p > 0 && p <= MAX_PIXELS);
        let Some(pixels) = pixels else {
            return Err(format!("frame {at}: impossible size {}×{}", h.width, h.height));
        };
        // Times only go forward, by less than a minute a frame: a recording is continuous.
        if h.t_us < self.last_t_us || h.t_us - self.last_t_us > MAX_GAP_US {
            return Err(format!("frame {at}: its time jumps from {} µs to {} µs", self.last_t_us, h.t_us));
        }
        // Grown as the bytes arrive: a header claiming a huge frame costs no more than the file.
        let len = pixels * 3;
        let mut rgb = Vec::with_capacity(len.min(1 << 20));
        (&mut self.input).take(len as u64).read_to_end(&mut rgb).map_err(|e| format!("frame {at}: {e}"))?;
        if rgb.len() != len {
            return Err(format!("frame {at}: cut short (the recording is truncated)"));
        }
        self.last_t_us = h.t_us;
        self.frames += 1;
        Ok(Some((h, rgb)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip() {
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        let h = |index, t_us| FrameHeader {
            index,
            width: 2,
            height: 1,
            t_us,
            face: Some([0.5, 0.5, 0.4]),
            performing: None,
        };
        w.write(&h(0, 0), &[1, 2, 3, 4, 5, 6]).unwrap();
        w.write(&h(1, 33_333), &[6, 5, 4, 3, 2, 1]).unwrap();
        let bytes = w.out;
        let mut r = RecordingReader::new(&bytes[..]).unwrap();
        assert_eq!(r.next_frame().unwrap(), Some((h(0, 0), vec![1, 2, 3, 4, 5, 6])));
        assert_eq!(r.next_frame().unwrap(), Some((h(1, 33_333), vec![6, 5, 4, 3, 2, 1])));
        assert_eq!(r.next_frame().unwrap(), None);
        assert!(RecordingReader::new(&b"hello\n"[..]).is_err());
    }
}
