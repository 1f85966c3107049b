//! The emergency stop that does not depend on the face: the space bar, a window's STOP button
//! and Ctrl-C press it, and the real-time loop sends `STOP` on its next frame.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A button shared between whoever presses it and the loop; clones press the same one.
#[derive(Debug, Clone, Default)]
pub struct StopButton {
    pressed: Arc<AtomicBool>,
    quit: Arc<AtomicBool>,
}

impl StopButton {
    /// Asks for a `STOP` now; the session goes on.
    pub fn press(&self) {
        self.pressed.store(true, Ordering::SeqCst);
    }

    /// Asks for a `STOP`, then the end of the session (Ctrl-C).
    pub fn quit(&self) {
        // Pressed before quitting is set: whoever sees the quit has a STOP to send, or sent it.
        self.press();
        self.quit.store(true, Ordering::SeqCst);
    }

    /// Whether it was pressed since the last call (and clears it).
    pub fn take(&self) -> bool {
        self.pressed.swap(false, Ordering::SeqCst)
    }

    /// Whether the session is to end.
    pub fn quitting(&self) -> bool {
        self.quit.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_press_is_taken_once_and_quit_presses_too() {
        let b = StopButton::default();
        let other = b.clone();
        assert!(!b.take());
        other.press();
        assert!(b.take() && !b.take() && !b.quitting());
        other.quit();
        assert!(b.take() && b.quitting());
    }
}
