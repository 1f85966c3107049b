//! The real-time loop shared by `control --source` and `demo`: frames → recognizer → events →
//! commands over the link, acks and robot state back, all of it kept in a [`SessionLog`];
//! optionally something that steers the synthetic actor from the robot's state (the demo's
//! pilot, a [`Steer`]). Runs on the calling thread; the link (our own [`Client`], on the tokio
//! runtime the caller entered, or any other [`CommandLink`]) carries the commands.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use facepilot_gestures::CLASSES;
use facepilot_protocol::message::{RobotState, Welcome};
use facepilot_protocol::{AckStatus, Client, ClientEvent, Command, CommandLink, now_us};

use crate::calibrate::{Adjustment, calibration_text};
use crate::monitor::{CommandStatus, LiveFrame, LogEntry};
use crate::recorder::{ImageFormat, SessionRecorder};
use crate::source::SourceError;
use crate::stop_button::StopButton;
use crate::trace::Trace;
use crate::{Event, FrameSource, Monitor, Pipeline};

/// Why the loop stopped early, or could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The frames could not be read.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// `--record`'s file could not be written.
    #[error("opening the recording: {0}")]
    Record(SourceError),
    /// `--trace`'s file could not be written.
    #[error("opening the trace: {0}")]
    Trace(SourceError),
    /// The server answered the hello with an error.
    #[error("the server refused us: {code}: {message}")]
    Refused {
        /// The error's code.
        code: String,
        /// Its message.
        message: String,
    },
    /// No connection came up in time.
    #[error("no connection to the robot within {0:.0} s")]
    NoConnection(f64),
}

/// Chooses the synthetic actor's next gesture from what the robot does (the demo's pilot).
pub trait Steer {
    /// The next gesture, by class name, given the robot's latest state (`None`: wait).
    fn decide(&mut self, state: &RobotState) -> Option<&'static str>;
    /// Whether it has nothing left to do (the loop then ends, once the last acks are in).
    fn done(&self) -> bool;
}

/// A command the loop sent.
#[derive(Debug, Clone)]
pub struct Sent {
    /// Its sequence number.
    pub seq: u64,
    /// The gesture that fired it (`None` for the face-lost `STOP`).
    pub gesture: Option<String>,
    /// The command.
    pub command: Command,
    /// The firing frame.
    pub frame: u64,
    /// The frame whose votes decided it: `frame`, but for a gesture that waited for its
    /// confirmation (`[supersede]`), the frame its wait began on.
    pub voted_frame: u64,
    /// Its capture time, µs.
    pub captured_at_us: u64,
    /// When it was handed to the link, µs.
    pub sent_at_us: u64,
}

/// The robot's answer to a command.
#[derive(Debug, Clone, Copy)]
pub struct Acked {
    /// When the robot executed it (server clock, the same machine here), µs.
    pub executed_at_us: u64,
    /// Sent → ack, µs.
    pub round_trip_us: u64,
    /// Refused by the robot's rules (e.g. PCK with nothing in reach).
    pub refused: bool,
}

/// Everything a session recorded.
#[derive(Debug, Clone, Default)]
pub struct SessionLog {
    /// Commands sent, in order.
    pub sent: Vec<Sent>,
    /// Answers by seq.
    pub acks: BTreeMap<u64, Acked>,
    /// Capture time of every frame, by index.
    pub frame_times: Vec<u64>,
    /// Recognizer time per frame, µs.
    pub processing_us: Vec<u64>,
    /// Recognizer time off the loop's thread (the extra views), µs in all.
    pub background_us: u64,
    /// Wall time of the session, s.
    pub wall_s: f64,
    /// Face-lost stops.
    pub face_lost: usize,
    /// The course's time, when the robot finished it.
    pub course_time_s: Option<f64>,
    /// Gates passed / total, parcel delivered.
    pub course: Option<(usize, usize, bool)>,
    /// What the user's calibration changed, when there was one.
    pub calibration: Option<Vec<Adjustment>>,
}

/// How the loop runs.
pub struct LoopOptions<'a> {
    /// Stop after this many seconds of frames (by their capture times: with a `--fast` source
    /// that is the frames' own clock, so a loaded machine still shows the whole script).
    pub duration_s: Option<f64>,
    /// A line per event on stderr.
    pub print: bool,
    /// Record the session here (MCAP: the frames, the recognizer's output, commands, acks and
    /// the robot's state).
    pub record: Option<&'a Path>,
    /// How the recording stores frames.
    pub record_format: ImageFormat,
    /// Write the per-frame probabilities here (CSV).
    pub trace: Option<&'a Path>,
    /// Steer the synthetic actor from the robot's state.
    pub pilot: Option<Box<dyn Steer>>,
    /// Publish the live state here, for a window (which may also ask the loop to stop).
    pub monitor: Option<Monitor>,
    /// The emergency stop: when pressed, `STOP` goes out on the next frame (and with
    /// [`StopButton::quit`], the session then ends).
    pub stop_button: Option<StopButton>,
}

fn line(t0: Instant, text: &str) {
    eprintln!("[{:>6.2} s] {text}", t0.elapsed().as_secs_f64());
}

/// Waits up to `timeout` for the link to come up; the server's welcome.
pub fn wait_connected(client: &mut Client, timeout: Duration) -> Result<Welcome, LiveError> {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        match client.try_event() {
            Some(ClientEvent::Connected(w)) => return Ok(w),
            Some(ClientEvent::ServerError(e)) => {
                return Err(LiveError::Refused { code: e.code, message: e.message });
            }
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    Err(LiveError::NoConnection(timeout.as_secs_f64()))
}

/// Records the robot's answer to a command; returns the state it carried.
fn record_ack(log: &mut SessionLog, ack: facepilot_protocol::Ack, round_trip_us: u64) -> RobotState {
    let refused = ack.status == AckStatus::Rejected;
    log.acks.insert(ack.seq, Acked { executed_at_us: ack.executed_at_us, round_trip_us, refused });
    ack.state
}

/// Runs the loop until the source ends, the duration passes or the pilot is done.
pub fn run_loop(
    source: &mut dyn FrameSource,
    pipeline: &mut Pipeline,
    client: &mut dyn CommandLink,
    opts: LoopOptions,
) -> Result<(SessionLog, Option<RobotState>), LiveError> {
    let mut log = SessionLog::default();
    let mut recorder = opts
        .record
        .map(|p| SessionRecorder::create(p, pipeline.classes(), opts.record_format))
        .transpose()
        .map_err(LiveError::Record)?;
    let mut trace = opts.trace.map(|p| Trace::create(p, pipeline.classes())).transpose().map_err(LiveError::Trace)?;
    let mut pilot = opts.pilot;
    let mut state: Option<RobotState> = None;
    let mut pending: Option<u64> = None; // the pilot's last command, until acked
    let mut idle_since: Option<u64> = None; // frame the actor became free
    let mut done_at: Option<Instant> = None;
    let t0 = Instant::now();
    if let Some(m) = &opts.monitor {
        m.lock().link = "connected".into(); // callers wait for the link before the loop
    }
    let mut first_capture_us: Option<u64> = None;
    loop {
        if done_at.is_some_and(|t| t.elapsed() > Duration::from_millis(1500)) {
            break;
        }
        if opts.monitor.as_ref().is_some_and(Monitor::stop_requested) {
            break;
        }
        let Some(frame) = source.next_frame()? else { break };
        // The robot halts 500 ms after the last frame this loop handled, heartbeats or not.
        client.mark_alive();
        let first = *first_capture_us.get_or_insert(frame.captured_at_us);
        if opts.duration_s.is_some_and(|d| frame.captured_at_us.saturating_sub(first) as f64 >= d * 1e6) {
            break;
        }
        if let Some(r) = recorder.as_mut() {
            r.frame(&frame)?;
        }
        log.frame_times.push(frame.captured_at_us);
        let mut out = pipeline.process(&frame);
        if let Some(changes) = &out.calibrated {
            if opts.print {
                line(t0, &format!("calibrated: {}", calibration_text(changes)));
            }
            log.calibration = Some(changes.clone());
        }
        // The emergency stop goes first, whatever the face says.
        // Read before the press: a quit seen here comes with a STOP sent now or on an earlier
        // frame, never a quit without one.
        let quitting = opts.stop_button.as_ref().is_some_and(StopButton::quitting);
        let pressed = opts.stop_button.as_ref().is_some_and(StopButton::take);
        let estop = pressed.then_some(Event::EmergencyStop { captured_at_us: frame.captured_at_us });
        let mut why_stop = "FACE LOST";
        for ev in estop.iter().chain(&out.events) {
            let (gesture, command, prob, voted_frame) = match ev {
                Event::EmergencyStop { .. } => {
                    why_stop = "EMERGENCY STOP";
                    (None, Command::Stop, 1.0, frame.index)
                }
                Event::Gesture { gesture, command: Some(c), probability, voted_frame, .. } => {
                    (Some(gesture.clone()), *c, *probability, *voted_frame)
                }
                Event::Gesture { gesture, command: None, probability, .. } => {
                    if opts.print {
                        line(t0, &format!("{gesture} (p {probability:.2}): no command bound"));
                    }
                    continue;
                }
                Event::FaceLost { .. } => {
                    why_stop = "FACE LOST";
                    log.face_lost += 1;
                    (None, Command::Stop, 1.0, frame.index)
                }
                Event::FaceBack { .. } => {
                    if opts.print {
                        line(t0, "face back");
                    }
                    continue;
                }
            };
            let seq = client.send(command, gesture.as_deref().map(|g| (g, prob)), Some(frame.captured_at_us));
            let sent_at_us = now_us();
            if opts.print {
                match &gesture {
                    Some(g) => line(t0, &format!("{g} (p {prob:.2}) → {command}  seq {seq}")),
                    None => line(t0, &format!("{why_stop} → {command}  seq {seq}")),
                }
            }
            pending = Some(seq);
            if let Some(m) = &opts.monitor {
                let entry = LogEntry {
                    t_s: t0.elapsed().as_secs_f64(),
                    seq,
                    gesture: gesture.clone(),
                    probability: prob,
                    command: command.to_string(),
                    status: CommandStatus::Pending,
                };
                m.lock().on_sent(entry, sent_at_us.saturating_sub(frame.captured_at_us) as f64 / 1e3);
            }
            let sent = Sent {
                seq,
                gesture,
                command,
                frame: frame.index,
                voted_frame,
                captured_at_us: frame.captured_at_us,
                sent_at_us,
            };
            if let Some(r) = recorder.as_mut() {
                r.sent(&sent)?;
            }
            log.sent.push(sent);
        }
        // The frame's commands are out: the rest of its work (the detector's look, when the
        // frame was cropped where the face had been) and what shows it.
        pipeline.frame_done(&frame, &mut out);
        log.processing_us.push(out.processing_us);
        log.background_us += out.background_us;
        if let Some(t) = trace.as_mut() {
            t.write(&frame, &out)?;
        }
        if let Some(r) = recorder.as_mut() {
            r.recognized(&frame, &out)?;
        }
        if let Some(m) = &opts.monitor {
            let mut s = m.lock();
            let live =
                LiveFrame { index: frame.index, width: frame.width, height: frame.height, rgb: frame.rgb.clone() };
            s.on_frame(live, frame.captured_at_us, out.processing_us);
            s.face = out.face;
            s.face_lost = out.face.is_none();
            s.calibrating = out.calibrating;
            if out.calibrated.is_some() {
                s.thresholds = pipeline.thresholds().to_vec();
            }
            s.probabilities = out.probabilities.clone();
        }
        if quitting {
            break; // Ctrl-C: the STOP is out; the last acks are awaited below
        }
        while let Some(ev) = client.try_event() {
            match ev {
                ClientEvent::Ack { ack, command, round_trip_us, .. } => {
                    if ack.status == AckStatus::Duplicate {
                        continue;
                    }
                    if opts.print {
                        let why = ack.reason.as_deref().map(|r| format!(" ({r})")).unwrap_or_default();
                        line(
                            t0,
                            &format!(
                                "  ack {command} seq {} {:?}{why} in {:.2} ms",
                                ack.seq,
                                ack.status,
                                round_trip_us as f64 / 1e3
                            ),
                        );
                    }
                    if pending == Some(ack.seq) {
                        pending = None;
                    }
                    if let Some(m) = &opts.monitor {
                        let ms = round_trip_us as f64 / 1e3;
                        let status = match ack.status {
                            AckStatus::Rejected => CommandStatus::Refused(ms),
                            _ => CommandStatus::Executed(ms),
                        };
                        m.lock().on_outcome(ack.seq, status);
                    }
                    if let Some(r) = recorder.as_mut() {
                        r.ack(&ack, &command.to_string(), round_trip_us)?;
                    }
                    state = Some(record_ack(&mut log, ack, round_trip_us));
                }
                ClientEvent::State(s) => {
                    if let Some(r) = recorder.as_mut() {
                        r.state(&s)?;
                    }
                    state = Some(s);
                }
                ClientEvent::Connected(_) => {
                    if let Some(m) = &opts.monitor {
                        m.lock().link = "connected".into();
                    }
                }
                ClientEvent::LinkLost(why) => {
                    if let Some(m) = &opts.monitor {
                        m.lock().link = format!("lost ({why}); reconnecting");
                    }
                    if opts.print {
                        line(t0, "link lost; reconnecting");
                    }
                }
                ClientEvent::Dropped { seq, command, reason } => {
                    if let Some(m) = &opts.monitor {
                        m.lock().on_outcome(seq, CommandStatus::Dropped);
                    }
                    if opts.print {
                        line(t0, &format!("  {command} seq {seq} dropped: {reason}"));
                    }
                    if pending == Some(seq) {
                        pending = None;
                    }
                }
                _ => {}
            }
        }
        // The pilot chooses the next gesture once the last one is over and answered.
        if let (Some(p), Some(s)) = (pilot.as_mut(), state.as_ref())
            && let Some(actor) = source.actor_mut()
        {
            let f = frame.index;
            let busy = actor.performances.last().is_some_and(|q| (f as f32) < q.end() + 10.0);
            // While the user's rest is calibrated the actor keeps a neutral face.
            if busy || pending.is_some() || out.calibrating {
                idle_since = None;
            } else {
                let since = *idle_since.get_or_insert(f);
                // Let the robot's state catch up (state arrives at 10 Hz) before deciding.
                if f >= since + 4 {
                    idle_since = None;
                    match p.decide(s) {
                        Some(g) => {
                            let class = CLASSES.iter().position(|c| *c == g).unwrap_or(0);
                            actor.perform(class, f as f32 + 2.0);
                        }
                        None if p.done() => {
                            done_at.get_or_insert_with(Instant::now);
                        }
                        None => {}
                    }
                }
            }
        }
    }
    // Let the last acks arrive.
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until && log.sent.iter().any(|s| !log.acks.contains_key(&s.seq)) {
        match client.try_event() {
            Some(ClientEvent::Ack { ack, command, round_trip_us, .. }) if ack.status != AckStatus::Duplicate => {
                if let Some(r) = recorder.as_mut() {
                    r.ack(&ack, &command.to_string(), round_trip_us)?;
                }
                state = Some(record_ack(&mut log, ack, round_trip_us));
            }
            Some(ClientEvent::State(s)) => {
                if let Some(r) = recorder.as_mut() {
                    r.state(&s)?;
                }
                state = Some(s);
            }
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(t) = trace.as_mut() {
        t.flush()?;
    }
    log.wall_s = t0.elapsed().as_secs_f64();
    if let Some(c) = state.as_ref().and_then(|s| s.course.as_ref()) {
        log.course = Some((c.gates_passed, c.gates_total, c.delivered));
        log.course_time_s = c.lap_time_s;
    }
    Ok((log, state))
}
