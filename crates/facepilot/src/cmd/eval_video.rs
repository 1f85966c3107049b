//! `facepilot eval-video --video FILE --labels FILE`: a labelled recording through the whole
//! recognizer (face front end, streaming model, events, bindings), as fast as it decodes but on
//! the recording's own clock, scored frame by frame and by event (`facepilot_demo::labelled`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_demo::labelled::{EventRecord, FrameRecord, RecordingScore, score};
use facepilot_model::infer::argmax;
use facepilot_vision::face_mesh::FaceMesh;
use facepilot_vision::labels::{Labels, Span};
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
    /// Also run MediaPipe's face mesh on each of those crops (not part of the recognizer: a
    /// measurement, docs/research/face-mesh.md) and write its face flag and five ratios per
    /// frame here (CSV); their means by labelled span are printed after the score.
    #[arg(long, value_name = "FILE")]
    mesh: Option<PathBuf>,
    /// Print the score as JSON.
    #[arg(long)]
    json: bool,
}

/// Plays, recognises and scores: the score, and with `--mesh` the mesh's table.
fn evaluate(a: &EvalVideoArgs) -> Result<(RecordingScore, Option<String>)> {
    facepilot_model::infer::set_threads(1);
    let (config, net) = facepilot_model::folder::load(&a.model)?;
    let partner = facepilot_model::folder::load_partner(&a.model, &config)?;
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
        .and_then(|p| p.with_partner(partner.as_ref()))
        .map_err(anyhow::Error::msg)?
        .calibrate(a.calibrate)
        .keep_crops(a.crops.is_some() || a.mesh.is_some());
    let mut mesh = match &a.mesh {
        Some(p) => Some(MeshTrace::create(p)?),
        None => None,
    };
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
        if let (Some(m), Some(crop)) = (mesh.as_mut(), out.crop.as_ref()) {
            m.write(f.index, t_s, labels.at(t_s), crop, size as usize)?;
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
    let table = mesh.map(MeshTrace::finish).transpose()?;
    Ok((score(&labels, &frames, &events), table))
}

/// `--mesh`: the face mesh's face flag and ratios on each crop, and their means by label.
struct MeshTrace {
    mesh: FaceMesh,
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    /// Labelled span → (frames, sums of the flag and the five ratios), in the order they come.
    by_span: Vec<(String, usize, [f64; 6])>,
}

impl MeshTrace {
    fn create(path: &std::path::Path) -> Result<Self> {
        let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        writeln!(out, "frame,t_s,label,presence,mouth_width,mouth_open,brow,eye_open,corner_lift")?;
        let mesh = FaceMesh::new().map_err(anyhow::Error::msg)?;
        Ok(Self { mesh, out, path: path.to_path_buf(), by_span: Vec::new() })
    }

    fn write(&mut self, frame: u64, t_s: f64, span: Option<&Span>, crop: &[u8], side: usize) -> Result<()> {
        let Some(m) = self.mesh.crop_landmarks(crop, side) else { return Ok(()) };
        let q = m.ratios();
        let v = [m.presence, q.mouth_width, q.mouth_open, q.brow, q.eye_open, q.corner_lift].map(f64::from);
        let label = span.map_or("-".to_string(), |s| s.label.to_string());
        writeln!(
            self.out,
            "{frame},{t_s:.3},{label},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            v[0], v[1], v[2], v[3], v[4], v[5]
        )
        .with_context(|| format!("writing {}", self.path.display()))?;
        let key =
            span.map_or("(unlabelled)".to_string(), |s| format!("{:>5.1}–{:<5.1} s {}", s.start_s, s.end_s, s.label));
        let i = match self.by_span.iter().position(|(k, ..)| *k == key) {
            Some(i) => i,
            None => {
                self.by_span.push((key, 0, [0.0; 6]));
                self.by_span.len() - 1
            }
        };
        let (_, n, sums) = &mut self.by_span[i];
        *n += 1;
        sums.iter_mut().zip(v).for_each(|(s, x)| *s += x);
        Ok(())
    }

    /// Flushes the CSV; the table of means.
    fn finish(mut self) -> Result<String> {
        self.out.flush().with_context(|| format!("writing {}", self.path.display()))?;
        let mut t = format!(
            "face mesh on the model's crop (means by span; per frame in {}):\n  {:<26} {:>6} {:>5} {:>6} {:>6} {:>6} {:>6} {:>7}\n",
            self.path.display(),
            "span",
            "frames",
            "face",
            "mouth",
            "open",
            "brow",
            "eye",
            "corners"
        );
        for (span, n, sums) in &self.by_span {
            let m = sums.map(|s| s / *n as f64);
            t.push_str(&format!(
                "  {span:<26} {n:>6} {:>5.2} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>+7.3}\n",
                m[0], m[1], m[2], m[3], m[4], m[5]
            ));
        }
        Ok(t)
    }
}

/// Runs `facepilot eval-video`.
pub fn run(a: EvalVideoArgs) -> Result<()> {
    let (s, mesh) = evaluate(&a)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        eprint!("{}", mesh.unwrap_or_default()); // stdout holds only the JSON
    } else {
        print!("{}{}", s.text(), mesh.unwrap_or_default());
    }
    Ok(())
}
