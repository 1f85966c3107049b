//! Opening facepilot's windows from a subcommand: the loop or the simulator keeps running on its
//! own threads while the window (which must own the main thread) shows it. Without the `view`
//! feature, or without a display, the subcommands stay headless.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use facepilot_sim::Arena;
use facepilot_sim::server::SimServer;
use facepilot_vision::Monitor;

/// Flags of the windowed subcommands.
#[derive(Args, Debug, Clone)]
pub struct WindowArgs {
    /// Save a PNG of the window after --screenshot-after seconds, then close it.
    #[arg(long, value_name = "FILE")]
    pub screenshot: Option<PathBuf>,
    /// When to take the screenshot.
    #[arg(long, value_name = "SECONDS", default_value_t = 6.0)]
    pub screenshot_after: f64,
}

/// What one window shows.
#[cfg_attr(not(feature = "view"), allow(dead_code))]
pub struct Show<'a> {
    /// Its title.
    pub title: &'a str,
    /// The simulator (and its arena) to draw in 3D.
    pub sim: Option<(&'a SimServer, Arena)>,
    /// The recognizer to show.
    pub monitor: Option<Monitor>,
    /// Close the window after this long.
    pub close_after_s: Option<f64>,
}

/// Whether this build has windows and a display to open them on.
pub fn available() -> bool {
    #[cfg(feature = "view")]
    {
        facepilot_view::display_available()
    }
    #[cfg(not(feature = "view"))]
    {
        false
    }
}

/// Before any thread starts: leaves one core to the recognizer when the window is drawn by Mesa's
/// software renderer (lavapipe), which otherwise takes them all and doubles the recognizer's time
/// per frame on two cores. A real GPU ignores the variable; an explicit `LP_NUM_THREADS` wins.
pub fn leave_a_core_to_the_recognizer() {
    if std::env::var_os("LP_NUM_THREADS").is_none() {
        // SAFETY: called at the start of a subcommand, before it starts any other thread.
        unsafe { std::env::set_var("LP_NUM_THREADS", "1") };
    }
}

/// Opens the window on this thread and returns when it closes.
pub fn open(show: Show, args: &WindowArgs) -> Result<()> {
    #[cfg(feature = "view")]
    {
        let opts = facepilot_view::ViewOptions {
            title: show.title.to_string(),
            sim: show.sim.map(|(server, arena)| facepilot_view::SimFeed::of(server, arena)),
            monitor: show.monitor,
            screenshot: args.screenshot.clone(),
            screenshot_after_s: args.screenshot_after,
            close_after_s: show.close_after_s,
            ..Default::default()
        };
        Ok(facepilot_view::run(opts)?)
    }
    #[cfg(not(feature = "view"))]
    {
        let _ = (show, args);
        anyhow::bail!("this facepilot was built without windows (cargo feature `view`)")
    }
}

/// How a loop running beside a window hands its [`Monitor`] over, once it has one.
pub struct Ready {
    tx: std::sync::mpsc::SyncSender<Monitor>,
    kept: std::sync::Arc<std::sync::Mutex<Option<Monitor>>>,
}

impl Ready {
    /// Gives the window the loop's monitor.
    pub fn send(self, m: Monitor) {
        *self.kept.lock().unwrap_or_else(|e| e.into_inner()) = Some(m.clone());
        let _ = self.tx.send(m);
    }
}

/// Runs `work` on its own thread while a window shows it. `work` builds its loop there (so
/// nothing it holds must cross threads), hands over the loop's [`Monitor`] through [`Ready`],
/// then runs. When the window cannot open, says why and lets `work` run headless. Closing the
/// window asks `work` to stop and waits for it; when `work` ends first, the window shows how
/// and closes itself a few seconds later.
pub fn alongside<T: Send + 'static>(
    title: &str,
    sim: Option<(&SimServer, Arena)>,
    args: &WindowArgs,
    work: impl FnOnce(Ready) -> Result<T> + Send + 'static,
) -> Result<T> {
    let (tx, monitor) = std::sync::mpsc::sync_channel(1);
    let kept = std::sync::Arc::new(std::sync::Mutex::new(None::<Monitor>));
    let ready = Ready { tx, kept: kept.clone() };
    let worker = std::thread::Builder::new().name("facepilot-loop".into()).spawn(move || {
        let result = work(ready);
        if let Some(m) = kept.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            let mut s = m.lock();
            if s.finished.is_none() {
                s.finished = Some(match &result {
                    Ok(_) => "the loop ended".to_string(),
                    Err(e) => format!("the loop failed: {e:#}"),
                });
            }
        }
        result
    })?;
    // A worker that fails before its loop starts drops `ready`: then its error is the answer.
    if let Ok(m) = monitor.recv() {
        let show = Show { title, sim, monitor: Some(m.clone()), close_after_s: None };
        match open(show, args) {
            Ok(()) => m.request_stop(), // the user closed it (or its screenshot is taken)
            Err(e) => eprintln!("warning: no window: {e:#}; carrying on headless"),
        }
    }
    worker.join().map_err(|_| anyhow::anyhow!("the real-time loop panicked"))?
}
