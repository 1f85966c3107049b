//! `facepilot eval-video --video FILE --labels FILE`: a labelled recording through the whole
//! recognizer (face front end, streaming model, events, bindings), as fast as it decodes but on
//! the recording's own clock, scored frame by frame and by event (`facepilot_demo::labelled`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_demo::labelled::{EventRecord, FrameRecord, RecordingScore, score};
use facepilot_model::infer::argmax;
use facepilot_vision::labels::Labels;
use facepilot_vision::{Event, FaceMode, Pace, Pipeline, SourceOptions};

/// Arguments of `facepilot eval-video`.
#[derive(Args, Debug)]
pub struct EvalVideoArgs {
    /// The recording: a video file (anything ffmpeg reads).
    #[arg(long, conflicts_with = "source", required_unless_present = "source")]
    video: Option<PathBuf>,
    /// Or any frame source (frames:DIR[@FPS], replay:FILE, video:FILE, synthetic[:SUBJECT]).
    #[arg(long)]
    source: Option<String>,
    /// Its labels: `start_s end_s label` lines (a class, `other` or `none`), `#` comments.
    #[arg(long)]
    labels: PathBuf,
    /// The model folder.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// A bindings profile (TOML); default: the model folder's profile.toml if it has one (an
    /// enrollment writes it), else DESIGN §2.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Seconds of calibration on the resting face first, as `control` does (0: none).
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, value_parser = super::seconds, allow_negative_numbers = true)]
    calibrate: f64,
    /// Write every frame's probabilities and events here (CSV).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Write the crop the model reads of each frame here, as `FRAME.png` (to look at what a real
    /// face becomes at the model's input); files of an earlier run in DIR are left as they are.
    #[arg(long, value_name = "DIR")]
    crops: Option<PathBuf>,
    /// Print the score as JSON.
    #[arg(long)]
    json: bool,
}

/// Plays, recognises and scores; the score for callers that want it.
pub fn evaluate(a: &EvalVideoArgs) -> Result<RecordingScore> {
    facepilot_model::infer::set_threads(1);
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let profile = super::profile_for(a.profile.as_deref(), &a.model)?;
    let classes = config.classes();
    let size = config.image_size as u32;
    let labels = Labels::read(&a.labels, &classes)?;
    let spec = match (&a.video, &a.source) {
        (Some(v), _) => format!("video:{}", v.display()),
        (None, Some(s)) => s.clone(),
        (None, None) => anyhow::bail!("give --video FILE or --source SPEC"),
    };
    let opts = SourceOptions { pace: Pace::Fast, seconds: labels.end_s() as f32, ..SourceOptions::default() };
    let mut source = facepilot_vision::source::open(&spec, &opts).with_context(|| format!("opening {spec}"))?;
    let mut pipeline = Pipeline::new(config, &net, &profile, FaceMode::Detector)
        .map_err(anyhow::Error::msg)?
        .calibrate(a.calibrate)
        .keep_crops(a.crops.is_some());
    if let Some(dir) = &a.crops {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut trace = match &a.trace {
        Some(p) => Some(facepilot_vision::trace::Trace::create(p, &classes)?),
        None => None,
    };
    let (mut frames, mut events, mut first) = (Vec::new(), Vec::new(), None);
    // Each frame's time by its index, to place a command by the frame that decided it.
    let mut time_of = std::collections::HashMap::new();
    while let Some(f) = source.next_frame()? {
        let mut out = pipeline.process(&f);
        pipeline.frame_done(&f, &mut out);
        let t_s = f.captured_at_us.saturating_sub(*first.get_or_insert(f.captured_at_us)) as f64 / 1e6;
        time_of.insert(f.index, t_s);
        if let Some(t) = trace.as_mut() {
            t.write(&f, &out)?;
        }
        if let (Some(dir), Some(crop)) = (&a.crops, out.crop.take()) {
            super::save_crop(&dir.join(format!("{:05}.png", f.index)), size, crop)?;
        }
        let top = out.probabilities.as_ref().map(|p| classes[argmax(p)].clone());
        frames.push(FrameRecord { t_s, face: out.face.is_some(), top });
        for e in &out.events {
            match e {
                Event::Gesture { gesture, command: Some(c), voted_frame, .. } => {
                    let voted_s = time_of.get(voted_frame).copied().unwrap_or(t_s);
                    events.push(EventRecord::Command {
                        t_s,
                        voted_s,
                        gesture: gesture.clone(),
                        command: c.to_string(),
                    });
                }
                Event::FaceLost { .. } => events.push(EventRecord::FaceLost { t_s }),
                _ => {}
            }
        }
    }
    if let Some(t) = trace.as_mut() {
        t.flush()?;
    }
    Ok(score(&labels, &frames, &events))
}

/// Runs `facepilot eval-video`.
pub fn run(a: EvalVideoArgs) -> Result<()> {
    let s = evaluate(&a)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", s.text());
    }
    Ok(())
}
