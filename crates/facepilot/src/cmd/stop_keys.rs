//! The emergency stop from the terminal while the recognizer runs: the space bar presses the
//! stop button, Ctrl-C sends `STOP` and ends the session (a second Ctrl-C ends the process at
//! once, should the loop itself be stuck). The terminal is not put in raw mode, so the loop's
//! log still prints line by line; only its line buffering and echo are off while it runs.

use facepilot_vision::StopButton;

/// Watches the keys and Ctrl-C until dropped (the terminal's settings are restored then).
pub struct StopKeys {
    #[cfg(unix)]
    saved: Option<libc::termios>,
}

impl StopKeys {
    /// Starts watching stdin (a terminal, or a pipe: a space byte presses the button too) and
    /// Ctrl-C, on the runtime `rt`.
    pub fn start(button: StopButton, rt: &tokio::runtime::Handle) -> Self {
        let keys = Self {
            #[cfg(unix)]
            saved: key_at_a_time(),
        };
        let on_key = button.clone();
        let _ = std::thread::Builder::new().name("stop-keys".into()).spawn(move || {
            use std::io::Read;
            let mut stdin = std::io::stdin();
            let mut byte = [0u8; 1];
            // Ends with stdin (closed, or not there at all).
            while let Ok(1) = stdin.read(&mut byte) {
                if byte[0] == b' ' {
                    on_key.press();
                }
            }
        });
        // Registered here, before the loop starts: a handler registered only when its task is
        // first polled leaves a window in which Ctrl-C kills the process without a STOP.
        #[cfg(unix)]
        {
            let _entered = rt.enter();
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt()) {
                Ok(mut interrupts) => {
                    rt.spawn(async move {
                        if interrupts.recv().await.is_some() {
                            first_ctrl_c(&button);
                        }
                        if interrupts.recv().await.is_some() {
                            std::process::exit(130);
                        }
                    });
                }
                Err(e) => eprintln!("warning: cannot watch Ctrl-C ({e}); the space bar still sends STOP"),
            }
        }
        #[cfg(not(unix))]
        rt.spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                first_ctrl_c(&button);
            }
            if tokio::signal::ctrl_c().await.is_ok() {
                std::process::exit(130);
            }
        });
        keys
    }
}

/// The first Ctrl-C: `STOP`, then the end of the session.
fn first_ctrl_c(button: &StopButton) {
    eprintln!("\nCtrl-C: sending STOP, then ending the session (Ctrl-C again: at once)");
    button.quit();
}

/// Switches a terminal on stdin to one key at a time without echo; the settings to restore.
#[cfg(unix)]
fn key_at_a_time() -> Option<libc::termios> {
    // SAFETY: termios is plain data; tcgetattr fills it or fails (not a terminal), and
    // tcsetattr only reads it.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(libc::STDIN_FILENO, &mut t) != 0 {
            return None;
        }
        let saved = t;
        t.c_lflag &= !(libc::ICANON | libc::ECHO);
        t.c_cc[libc::VMIN] = 1;
        t.c_cc[libc::VTIME] = 0;
        (libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &t) == 0).then_some(saved)
    }
}

impl Drop for StopKeys {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let Some(saved) = self.saved {
            // SAFETY: restoring the settings tcgetattr gave us.
            unsafe {
                libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &saved);
            }
        }
    }
}
