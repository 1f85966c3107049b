//! `facepilot enroll`: a guided session of the user's own gestures (or a recording and its
//! labels), and the personal model fine-tuned on it, written as a model folder that `control
//! --model DIR` and `demo --model DIR` take with its profile.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use facepilot_data::actor::Script;
use facepilot_enroll::{
    Ask, Cue, EnrollOptions, EnrollReport, Pace as PromptPace, Plan, Session, enroll_model, try_round,
};
use facepilot_train::Progress;
use facepilot_vision::labels::Labels;
use facepilot_vision::{FaceMode, Pace, Pipeline, SourceOptions};

/// Arguments of `facepilot enroll`.
#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["source", "from"])))]
pub struct EnrollArgs {
    /// Where the user is: camera[:N], synthetic[:SUBJECT] (the actor follows the prompts), or
    /// video:FILE / frames:DIR[@FPS] / replay:FILE (played as if live).
    #[arg(long)]
    source: Option<String>,
    /// Train from a recording made elsewhere (a video, a frame folder or a replay file) and its
    /// labels (`--labels`), instead of a guided session.
    #[arg(long, requires = "labels", value_name = "RECORDING")]
    from: Option<String>,
    /// The labels of --from: `start_s end_s label` lines (the format of
    /// ../shared/realface/labels.txt); `other` is a face meaning no gesture (learnt as neutral).
    #[arg(long, value_name = "FILE")]
    labels: Option<PathBuf>,
    /// The personal model folder to write (model.safetensors, config.json, profile.toml, report,
    /// and session/ with the recording and its labels).
    #[arg(long)]
    out: PathBuf,
    /// The gestures to enrol (comma-separated); default: every gesture the model knows. A name
    /// the model does not know becomes a custom class of the personal model (the synthetic
    /// actor can perform `eyes_closed`); bind it with --bind.
    #[arg(long, value_delimiter = ',')]
    gestures: Option<Vec<String>>,
    /// Times each gesture is asked for.
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// The model to start from.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// The bindings profile the personal one keeps (default: DESIGN §2's).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Bind a gesture to a command in the personal profile (e.g. `eyes_closed=STOP`); repeatable.
    #[arg(long, value_name = "GESTURE=COMMAND")]
    bind: Vec<String>,
    /// Keep the session's recording once trained (false: delete it; the labels stay).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    keep_frames: bool,
    /// Most training epochs (early stopping on the held-out repetitions usually ends sooner).
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Seconds the training may take (0: no limit): no epoch starts that would not leave time
    /// for the last one on every repetition; the best epoch so far is kept.
    #[arg(long, default_value_t = 170.0, value_name = "SECONDS", value_parser = super::seconds)]
    time_budget: f64,
    /// Peak learning rate of the fine-tuning.
    #[arg(long, default_value_t = 3e-4)]
    lr: f64,
    /// Synthetic subjects whose clips of every class are replayed in training.
    #[arg(long, default_value_t = 6)]
    replay_subjects: usize,
    /// Times each personal gesture clip is repeated in an epoch (they are few beside the neutral ones).
    #[arg(long, default_value_t = 6)]
    gesture_repeat: usize,
    /// Train on copies of each gesture clip played slower and faster too (0.6×, 0.8×, 1.25×), so
    /// that a gesture is not told from another by how long it lasts (false: the clips as
    /// recorded).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    stretch: bool,
    /// Roll two of the three stretched copies of each gesture's clip, one each way (not
    /// head_tilt's): the gesture with the head rolled, which an upright session does not show
    /// (false: the copies upright)
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    roll: bool,
    /// The model is the mean of the weights of the best epoch and of the epochs after it, rather
    /// than the one epoch a few held-out clips happened to score best (off by default: it held a
    /// hard face's puff on more training seeds, but made another face's rest fire; docs/enroll.md)
    #[arg(long, default_value_t = false, action = clap::ArgAction::Set)]
    average_epochs: bool,
    /// Share of training windows given blobs of colour around the face, in the face's own colour
    /// or another: things behind you that the room you enrolled in did not have (0: none)
    #[arg(long, default_value_t = 0.5, value_parser = super::share)]
    backdrop: f32,
    /// Share of the starting model's weights in the personal model's, the fine-tuned ones' being
    /// the rest (0: the fine-tuned weights alone). 0.5 kept a synthetic face's rest in another room
    /// from firing, but lost much of what a real face's short enrollment taught (docs/enroll.md)
    #[arg(long, default_value_t = 0.0, value_parser = super::share)]
    base_mix: f32,
    /// Seed of the synthetic actor's behaviour, replay and training.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames as fast as they can be processed (the default for the synthetic actor: nobody waits for it).
    #[arg(long, conflicts_with = "real_time")]
    fast: bool,
    /// The synthetic actor at 30 FPS, as a person would be (to watch it with --gui).
    #[arg(long)]
    real_time: bool,
    /// Only record the session (and its labels); train later with --from.
    #[arg(long)]
    no_train: bool,
    /// No "try it" round after training (each gesture once more, through the new model).
    #[arg(long)]
    no_try: bool,
    /// After the try round, record the missed gestures again and train once more without asking
    /// (the synthetic actor does so anyway when there is no terminal to ask: it follows prompts).
    #[arg(long, conflicts_with = "no_redo")]
    redo_missed: bool,
    /// After the try round, never record the missed gestures again.
    #[arg(long)]
    no_redo: bool,
    /// Show the session in a window too: the frame and face box, the prompt, a progress bar.
    #[arg(long)]
    gui: bool,
    #[command(flatten)]
    window: super::window::WindowArgs,
    #[command(flatten)]
    common: super::Common,
}

/// The frame source a `--from` recording is played through.
fn recording_spec(from: &str) -> String {
    if from.contains(':') && ["video:", "frames:", "replay:"].iter().any(|p| from.starts_with(p)) {
        return from.to_string();
    }
    let p = Path::new(from);
    if p.is_dir() {
        format!("frames:{from}")
    } else if matches!(p.extension().and_then(|e| e.to_str()), Some("mcap" | "rec" | "replay" | "fprec")) {
        format!("replay:{from}")
    } else {
        format!("video:{from}")
    }
}

/// Runs `facepilot enroll`.
pub fn run(a: EnrollArgs) -> Result<()> {
    if a.gui && a.source.is_some() && super::window::available() {
        super::window::leave_a_core_to_the_recognizer();
        let window = a.window.clone();
        return super::window::alongside("facepilot enroll", None, &window, move |ready| enroll(a, Some(ready)));
    }
    if a.gui {
        eprintln!(
            "warning: no window (no display, no --source, or built without `view`); the prompts are in the terminal"
        );
    }
    enroll(a, None)
}

/// The enrollment, its session shown by the window `gui` is ready for, if any.
fn enroll(a: EnrollArgs, gui: Option<super::window::Ready>) -> Result<()> {
    a.common.apply();
    let (config, _) = facepilot_model::folder::load(&a.model)?;
    // Enrollment's cuts and fine-tuning read RGB crops; it does not convert them yet.
    anyhow::ensure!(
        !config.luma_mesh(),
        "{}: this model reads the luminance-and-mesh input, which enrollment does not make yet; \
         enroll from an RGB model (models/default)",
        a.model.display()
    );
    let mut classes = config.classes();
    let mut profile = super::profile_for(a.profile.as_deref(), &a.model)?;
    // Gestures the model does not know are custom classes.
    let new_classes: Vec<String> = a.gestures.iter().flatten().filter(|g| !classes.contains(g)).cloned().collect();
    for g in &new_classes {
        anyhow::ensure!(
            !g.is_empty() && g.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'),
            "--gestures: a custom class name is lower-case letters, digits and _, not {g:?}"
        );
    }
    classes.extend(new_classes.iter().cloned());
    for b in &a.bind {
        let Some((g, c)) = b.split_once('=') else { bail!("--bind {b:?}: expected GESTURE=COMMAND") };
        anyhow::ensure!(
            classes.iter().any(|k| k == g),
            "--bind {b:?}: {g:?} is not a class of the personal model ({})",
            classes.join(", ")
        );
        let command = c.parse().map_err(|e| anyhow::anyhow!("--bind {b:?}: {e}"))?;
        profile.bindings.insert(g.to_string(), command);
    }
    let size = config.image_size;
    let session_dir = a.out.join("session");
    std::fs::create_dir_all(&session_dir).with_context(|| format!("creating {}", session_dir.display()))?;
    let quiet = a.common.quiet;
    let tty = std::io::stderr().is_terminal();
    let opts = EnrollOptions {
        epochs: a.epochs,
        lr: a.lr,
        replay_subjects: a.replay_subjects,
        gesture_repeat: a.gesture_repeat,
        stretch: a.stretch,
        roll: a.roll,
        average_tail: a.average_epochs,
        backdrop: a.backdrop,
        base_mix: a.base_mix,
        time_budget_s: a.time_budget,
        seed: a.seed,
        new_classes,
        ..EnrollOptions::default()
    };
    let mut bar = TrainBar { quiet, tty, t0: Instant::now(), epochs: a.epochs };
    let labels_path = session_dir.join("labels.txt");
    if let Some(from) = &a.from {
        let labels = Labels::read(a.labels.as_ref().expect("clap requires --labels with --from"), &classes)?;
        let spec = recording_spec(from);
        let source_opts = SourceOptions { pace: Pace::Fast, ..SourceOptions::default() };
        let mut source =
            facepilot_vision::source::open(&spec, &source_opts).with_context(|| format!("opening {spec}"))?;
        let crops = read_crops(source.as_mut(), size, quiet)?;
        anyhow::ensure!(!crops.is_empty(), "{from}: the recording has no frames");
        std::fs::write(&labels_path, labels.to_text())?;
        if a.no_train {
            return Ok(());
        }
        let report = enroll_model(&crops, size, &labels, &a.model, &profile, &a.out, &opts, &mut |p| bar.report(p))?;
        return print_report(&a, &report);
    }
    let spec = a.source.as_deref().expect("clap requires --source or --from");
    let gestures: Vec<String> = match &a.gestures {
        Some(g) => g.clone(),
        None => classes.iter().filter(|c| *c != "neutral").cloned().collect(),
    };
    anyhow::ensure!(
        !gestures.iter().any(|g| g == "neutral"),
        "--gestures: neutral is asked for anyway (rest, talk, look around)"
    );
    if spec.starts_with("synthetic") {
        for g in &gestures {
            anyhow::ensure!(
                facepilot_gestures::gesture_id(g).is_some(),
                "--gestures: the synthetic actor cannot perform {g:?} (it performs {} and {})",
                facepilot_gestures::CLASSES[1..].join(", "),
                facepilot_gestures::CUSTOM_GESTURES.join(", ")
            );
        }
    }
    anyhow::ensure!(a.reps >= 1, "--reps must be at least 1");
    let pace = PromptPace::default();
    let plan = Plan::new(&gestures, a.reps, pace);
    let synthetic = spec.starts_with("synthetic");
    let source_opts = SourceOptions {
        pace: if a.fast || (synthetic && !a.real_time) { Pace::Fast } else { Pace::RealTime },
        // Room for every prompt to be asked again, the try round and a redo.
        seconds: (plan.seconds() * 2.0 * f64::from(facepilot_enroll::session::MAX_REPEATS as u32) + 60.0) as f32,
        script: Some(Script::default()),
        seed: a.seed,
        ..SourceOptions::default()
    };
    let mut source = facepilot_vision::source::open(spec, &source_opts).with_context(|| format!("opening {spec}"))?;
    if !quiet {
        eprintln!(
            "enrolling from {}: {} gestures × {} (about {:.0} s); follow the prompts",
            source.describe(),
            gestures.len(),
            a.reps,
            plan.seconds()
        );
    }
    let video = session_dir.join("session.mcap");
    let mut session = Session::new(size, Some(&video))?;
    let monitor = gui.map(|ready| {
        let m = facepilot_vision::Monitor::new(&source.describe(), &classes, &[]);
        ready.send(m.clone());
        m
    });
    if let Some(m) = &monitor {
        session = session.with_monitor(m.clone());
    }
    let mut show = Prompter::new(quiet, tty);
    session.run(source.as_mut(), &plan, &mut |c| show.cue(c))?;
    show.done();
    let said = |session: &Session| {
        let (repeated, given_up) = session.repeats();
        if !quiet {
            eprintln!(
                "recorded {} frames ({} with a face), {repeated} prompts asked again{}",
                session.crops().len(),
                session.faces(),
                if given_up.is_empty() { String::new() } else { format!("; given up: {}", given_up.join(", ")) }
            );
        }
    };
    said(&session);
    std::fs::write(&labels_path, session.labels().to_text())?;
    if !quiet {
        eprintln!("session saved in {} (labels.txt, session.mcap)", session_dir.display());
    }
    if a.no_train {
        session.finish()?;
        return Ok(());
    }
    let mut report =
        enroll_model(session.crops(), size, &session.labels(), &a.model, &profile, &a.out, &opts, &mut |p| {
            bar.report(p)
        })?;
    print_report(&a, &report)?;
    if !a.no_try {
        let missed = try_it(&a, source.as_mut(), &gestures, &mut session.next_frame, quiet, tty)?;
        let terminal = tty && std::io::stdin().is_terminal();
        let redo = match redo_answer(&missed, a.redo_missed, a.no_redo, synthetic, terminal) {
            Some(answer) => answer,
            None => ask(&format!("record {} again and train once more? [y/N] ", missed.join(", "))),
        };
        if redo {
            if !quiet && !a.redo_missed && !terminal {
                eprintln!("recording {} again (the synthetic actor's answer; --no-redo to skip)", missed.join(", "));
            }
            let mut show = Prompter::new(quiet, tty);
            session.run(source.as_mut(), &Plan::gestures_only(&missed, a.reps, pace), &mut |c| show.cue(c))?;
            show.done();
            said(&session);
            std::fs::write(&labels_path, session.labels().to_text())?;
            bar.t0 = Instant::now();
            report =
                enroll_model(session.crops(), size, &session.labels(), &a.model, &profile, &a.out, &opts, &mut |p| {
                    bar.report(p)
                })?;
            print_report(&a, &report)?;
            try_it(&a, source.as_mut(), &missed, &mut session.next_frame, quiet, tty)?;
        }
    }
    session.finish()?;
    if let Some(m) = &monitor {
        m.lock().finished =
            Some(format!("personal model written to {}; the window closes in a few seconds", a.out.display()));
    }
    if !a.keep_frames {
        let _ = std::fs::remove_file(&video);
        if !quiet {
            eprintln!("--keep-frames false: {} deleted (the labels stay)", video.display());
        }
    }
    Ok(())
}

/// Whether the gestures the try round `missed` are recorded again, or `None`: ask the person at the
/// terminal. Without a terminal nobody can answer, but the synthetic actor follows prompts as a
/// person would and says yes: a scripted enrollment of it otherwise keeps a model that misses.
fn redo_answer(missed: &[String], redo: bool, no_redo: bool, synthetic: bool, terminal: bool) -> Option<bool> {
    if missed.is_empty() || no_redo {
        Some(false)
    } else if redo {
        Some(true)
    } else if terminal {
        None
    } else {
        Some(synthetic)
    }
}

/// Asks a yes/no question on the terminal.
fn ask(question: &str) -> bool {
    eprint!("{question}");
    let mut line = String::new();
    std::io::stdin().read_line(&mut line).is_ok() && matches!(line.trim(), "y" | "Y" | "yes")
}

/// The "try it" round with the personal model just written: each gesture once; returns the missed ones.
fn try_it(
    a: &EnrollArgs,
    source: &mut dyn facepilot_vision::FrameSource,
    gestures: &[String],
    next_frame: &mut u64,
    quiet: bool,
    tty: bool,
) -> Result<Vec<String>> {
    let (config, net) = facepilot_model::folder::load(&a.out)?;
    let profile = super::profile_for(None, &a.out)?;
    let mut pipeline = Pipeline::new(config, &net, &profile, FaceMode::Detector).map_err(anyhow::Error::msg)?;
    if !quiet {
        eprintln!("try it: each gesture once more, through your model");
    }
    let mut show = Prompter::new(quiet, tty);
    let plan = Plan::gestures_only(gestures, 1, PromptPace::default());
    let results = try_round(source, &plan, &mut pipeline, next_frame, &mut |c| show.cue(c))?;
    show.done();
    let mut missed = Vec::new();
    for r in &results {
        let others =
            if r.others.is_empty() { String::new() } else { format!(" (also fired: {})", r.others.join(", ")) };
        println!("  {:<16} {}{others}", r.gesture, if r.hit { "fired" } else { "MISSED" });
        if !r.hit {
            missed.push(r.gesture.clone());
        }
    }
    println!("try it: {} of {} gestures fired", results.len() - missed.len(), results.len());
    Ok(missed)
}

fn print_report(a: &EnrollArgs, report: &EnrollReport) -> Result<()> {
    if a.common.json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(());
    }
    println!(
        "personal model in {}: held-out repetitions {:.1} % (the model it started from: {:.1} %), best epoch {} of {}{}, trained in {:.0} s",
        a.out.display(),
        report.accuracy * 100.0,
        report.base_accuracy * 100.0,
        report.best_epoch,
        report.epochs,
        match report.averaged_epochs {
            1 => String::new(),
            n => format!(" (averaged with the {} after it)", n - 1),
        },
        report.train_seconds
    );
    if report.stopped_by_time_budget {
        println!(
            "(the time budget, --time-budget {:.0} s, ended the training: the best epoch so far is kept)",
            a.time_budget
        );
    }
    if !report.calibration.is_empty() {
        println!("profile.toml, calibrated on your rest: {}", report.calibration.join("; "));
    }
    println!("use it: facepilot control --model {} --source …  (or demo --model {})", a.out.display(), a.out.display());
    Ok(())
}

/// Every frame of `source` cropped around its tracked face (`None` without one), as the session does.
fn read_crops(
    source: &mut dyn facepilot_vision::FrameSource,
    size: usize,
    quiet: bool,
) -> Result<Vec<Option<Vec<u8>>>> {
    let mut finder = facepilot_vision::face::FaceFinder::new(300).map_err(anyhow::Error::msg)?;
    let mut crops = Vec::new();
    while let Some(f) = source.next_frame()? {
        let found = finder.find(&f.rgb, f.width, f.height, f.captured_at_us);
        crops.push(found.map(|d| facepilot_gestures::crop_resize(&f.rgb, f.width, f.height, d.crop, size)));
        if !quiet && crops.len().is_multiple_of(300) {
            eprintln!("  read {} frames", crops.len());
        }
    }
    Ok(crops)
}

/// The prompts in the terminal: a line per prompt, the countdown and the hold on it.
struct Prompter {
    quiet: bool,
    tty: bool,
    line: String,
    progress: f64,
    face: bool,
}

impl Prompter {
    fn new(quiet: bool, tty: bool) -> Self {
        Self { quiet, tty, line: String::new(), progress: 0.0, face: true }
    }

    fn draw(&self) {
        if self.quiet || !self.tty {
            return;
        }
        let filled = (self.progress * 30.0) as usize;
        let face = if self.face { "" } else { "  (no face: look at the camera)" };
        eprint!("\r\x1b[2K[{}{}] {}{face}", "#".repeat(filled), ".".repeat(30 - filled), self.line);
        let _ = std::io::stderr().flush();
    }

    fn say(&mut self, text: String) {
        self.line = text;
        if !self.tty && !self.quiet {
            eprintln!("  {}", self.line);
        }
        self.draw();
    }

    fn cue(&mut self, c: Cue) {
        match c {
            Cue::Prompt { number, of, prompt } => {
                let what = match &prompt.ask {
                    Ask::Gesture(g) => format!("{} (round {})", g.replace('_', " "), prompt.rep + 1),
                    other => other.instruction(),
                };
                self.say(format!("{number}/{of}: {what}"));
            }
            Cue::Countdown(s) => {
                let base = self.line.split(" — ").next().unwrap_or("").to_string();
                self.say(format!("{base} — in {s}…"));
            }
            Cue::Now => {
                let base = self.line.split(" — ").next().unwrap_or("").to_string();
                self.say(format!("{base} — NOW, and hold it"));
            }
            Cue::Relax => {
                let base = self.line.split(" — ").next().unwrap_or("").to_string();
                self.say(format!("{base} — relax"));
            }
            Cue::Again => self.say("the face was lost: once more".into()),
            Cue::Frame { face, progress } => {
                let changed = face != self.face || (progress - self.progress) > 0.01;
                self.face = face;
                self.progress = progress;
                if changed {
                    self.draw();
                }
            }
        }
    }

    fn done(&self) {
        if !self.quiet && self.tty {
            eprintln!();
        }
    }
}

/// Training's progress: steps with the time left, a line per epoch.
struct TrainBar {
    quiet: bool,
    tty: bool,
    t0: Instant,
    epochs: usize,
}

impl TrainBar {
    fn report(&mut self, p: Progress) {
        if self.quiet {
            return;
        }
        match p {
            Progress::Step { epoch, step, steps, loss, .. } if self.tty => {
                let done = (epoch - 1) * steps + step;
                let per = self.t0.elapsed().as_secs_f64() / done as f64;
                let left = per * (self.epochs * steps - done) as f64;
                eprint!(
                    "\r\x1b[2Ktraining: epoch {epoch}/{} step {step}/{steps} loss {loss:.3}, at most {left:.0} s left",
                    self.epochs
                );
            }
            Progress::Epoch { record, best } => {
                if self.tty {
                    eprint!("\r\x1b[2K");
                }
                eprintln!(
                    "epoch {}: train loss {:.3}, held-out loss {:.3}, accuracy {:.1} %{} ({:.0} s)",
                    record.epoch,
                    record.train_loss,
                    record.val_loss,
                    record.val_acc * 100.0,
                    if best { ", best so far" } else { "" },
                    self.t0.elapsed().as_secs_f64()
                );
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::redo_answer;

    #[test]
    fn missed_gestures_are_redone_when_asked_to_or_by_the_synthetic_actor_alone() {
        let missed = vec!["puff_cheeks".to_string()];
        // (redo, no_redo, synthetic, terminal) → answer
        assert_eq!(redo_answer(&[], true, false, true, false), Some(false), "nothing missed");
        assert_eq!(redo_answer(&missed, true, false, false, false), Some(true));
        assert_eq!(redo_answer(&missed, false, true, true, false), Some(false));
        assert_eq!(redo_answer(&missed, false, false, false, true), None, "a person at a terminal is asked");
        assert_eq!(redo_answer(&missed, false, false, true, true), None, "so is one watching the actor");
        assert_eq!(redo_answer(&missed, false, false, true, false), Some(true), "the actor, with nobody to ask");
        assert_eq!(redo_answer(&missed, false, false, false, false), Some(false), "a camera with nobody to ask");
    }
}
