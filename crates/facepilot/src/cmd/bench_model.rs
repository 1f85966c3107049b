//! `facepilot bench model`: the engine beside ONNX Runtime, batch 1.
//!
//! Two shapes: the reference's (width 1.0, 112², random weights; its ONNX files are in
//! `../shared/anchors/`) and the shipped model's own (`models/default`, exported with the
//! reference by `scripts/export_onnx.py` into `crates/facepilot/anchors/`). ONNX Runtime runs
//! in a Python child (`scripts/ort_bench.py --serve`) that stays loaded; rounds of our cases
//! and of its cases alternate, so that both sides see the same load on a shared machine (a
//! neighbour's load moved one side's median by 2× between two runs otherwise).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result};
use burn::prelude::*;
use burn::tensor::TensorData;
use clap::Args;
use facepilot_demo::stats::{percentile, sorted};
use facepilot_model::engine::FastGba;
use facepilot_model::infer::cpu;
use facepilot_model::{Gba, GbaConfig};
use serde::Serialize;

use super::Common;

#[derive(Args, Debug)]
pub struct ModelBench {
    /// Timed runs per case, over all rounds.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Rounds: each times every case (ours, then ONNX Runtime's) for runs / rounds runs.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// Untimed warm-up runs per case.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// ONNX Runtime timing script (needs `pip install onnxruntime numpy`); `none` to skip.
    #[arg(long, default_value = "scripts/ort_bench.py")]
    ort: String,
    /// Folders of ONNX anchors timed by ONNX Runtime: the reference shape's (`../shared`) and
    /// the shipped model's, exported with the reference by `scripts/export_onnx.py`.
    #[arg(long, value_delimiter = ',', default_value = "../shared/anchors,crates/facepilot/anchors")]
    anchors: Vec<PathBuf>,
    /// The shipped model, timed at its own shape (width, image size, frames); `none` to skip.
    #[arg(long, default_value = "models/default")]
    model: String,
    /// Time burn's network without folding BatchNorm into the convolutions.
    #[arg(long)]
    unfolded: bool,
}

/// Pause between our rounds and ONNX Runtime's.
const SETTLE: std::time::Duration = std::time::Duration::from_millis(30);

/// One timed case.
#[derive(Debug, Serialize)]
struct Timing {
    case: String,
    median_ms: f64,
    p90_ms: f64,
    runs: usize,
}

impl Timing {
    fn of(case: &str, ms: Vec<f64>) -> Self {
        let ms = sorted(ms);
        Self { case: case.into(), median_ms: percentile(&ms, 0.5), p90_ms: percentile(&ms, 0.9), runs: ms.len() }
    }
}

/// A case of ours, and the ONNX anchor it is compared with.
struct Case<'a> {
    name: String,
    run: Box<dyn FnMut() + 'a>,
    anchor: Option<String>,
    ms: Vec<f64>,
}

impl<'a> Case<'a> {
    fn new(name: impl Into<String>, anchor: Option<&str>, run: impl FnMut() + 'a) -> Self {
        Self { name: name.into(), run: Box::new(run), anchor: anchor.map(str::to_string), ms: Vec::new() }
    }

    fn time(&mut self, runs: usize) {
        for _ in 0..runs {
            let t0 = Instant::now();
            (self.run)();
            self.ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
}

/// ONNX Runtime in a child process, its sessions loaded.
struct Ort {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    version: String,
    ms: std::collections::BTreeMap<String, Vec<f64>>,
}

impl Ort {
    fn start(script: &Path, files: &[PathBuf], threads: usize, warmup: usize) -> Result<Self> {
        anyhow::ensure!(script.is_file(), "{} not found (pass --ort PATH or --ort none)", script.display());
        anyhow::ensure!(!files.is_empty(), "no ONNX anchors found (--anchors DIRS)");
        let mut child = Command::new("python3")
            .arg(script)
            .args(["--serve", "--threads", &threads.to_string(), "--warmup", &warmup.to_string()])
            .args(files)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting python3")?;
        let (stdin, stdout) = (child.stdin.take(), child.stdout.take());
        let (Some(stdin), Some(stdout)) = (stdin, stdout) else { anyhow::bail!("python3's pipes") };
        let mut ort =
            Self { child, stdin, stdout: BufReader::new(stdout), version: String::new(), ms: Default::default() };
        let ready: serde_json::Value = match ort.line() {
            Ok(l) => serde_json::from_str(&l).with_context(|| format!("the anchor script said: {l}"))?,
            Err(e) => {
                let mut err = String::new();
                if let Some(mut s) = ort.child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut s, &mut err);
                }
                let last = err.lines().last().unwrap_or("").to_string();
                return Err(e.context(format!("{} failed (pip install onnxruntime numpy?): {last}", script.display())));
            }
        };
        ort.version = ready["onnxruntime"].as_str().unwrap_or("").to_string();
        Ok(ort)
    }

    fn line(&mut self) -> Result<String> {
        let mut l = String::new();
        anyhow::ensure!(self.stdout.read_line(&mut l)? > 0, "the anchor script ended");
        Ok(l)
    }

    fn time(&mut self, name: &str, runs: usize) -> Result<()> {
        writeln!(self.stdin, "{name} {runs}")?;
        self.stdin.flush()?;
        let l = self.line()?;
        let ms: Vec<f64> = serde_json::from_str(&l).with_context(|| format!("the anchor script said: {l}"))?;
        self.ms.entry(name.to_string()).or_default().extend(ms);
        Ok(())
    }
}

impl Drop for Ort {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fixed pseudo-random input (xorshift) of `n` values in [-1, 1), so every run times the same
/// numbers.
fn rand(n: usize) -> Vec<f32> {
    let mut s = 0x9E3779B97F4A7C15u64;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Runs `facepilot bench model`.
pub fn run(m: ModelBench, common: &Common) -> Result<()> {
    let device = cpu();
    let say = |s: &str| {
        if !common.quiet && !common.json {
            eprintln!("{s}");
        }
    };
    let net = Gba::new(&GbaConfig::new().with_num_classes(10), &device)?;
    let net = if m.unfolded { net } else { net.fold() };
    let fast = FastGba::new(&net).with_threads(common.threads);
    let shipped = match m.model.as_str() {
        "none" => None,
        dir => {
            let (config, shipped) = facepilot_model::folder::load(Path::new(dir))
                .with_context(|| format!("loading {dir} (or pass --model none)"))?;
            Some((config, FastGba::new(&shipped).with_threads(common.threads)))
        }
    };
    let shipped_inputs = shipped.as_ref().map(|(c, _)| {
        let (s, t) = (c.image_size, c.frames);
        let clip = Tensor::<5>::from_data(TensorData::new(rand(t * 3 * s * s), [1, t, 3, s, s]), &device);
        (rand(3 * s * s), clip)
    });

    let f112 = rand(3 * 112 * 112);
    let f224 = rand(3 * 224 * 224);
    let t4 = |v: &[f32], s: usize| Tensor::<4>::from_data(TensorData::new(v.to_vec(), [1, 3, s, s]), &device);
    let (x112, x224) = (t4(&f112, 112), t4(&f224, 224));
    let clip = Tensor::<5>::from_data(TensorData::new(rand(8 * 3 * 112 * 112), [1, 8, 3, 112, 112]), &device);
    let window = rand(8 * 256);
    let feats = Tensor::<3>::from_data(TensorData::new(window.clone(), [1, 8, 256]), &device);
    let mut cases = vec![
        Case::new("backbone_112", Some("frame_backbone_112"), || {
            let _ = fast.engine.feature_map(&f112, 112);
        }),
        Case::new("frame_features_112", None, || {
            let _ = fast.engine.frames(&f112, 1, 112);
        }),
        Case::new("burn_frame_features_112", None, || {
            let _ = net.frame_features(x112.clone()).into_data();
        }),
        Case::new("backbone_224", None, || {
            let _ = fast.engine.feature_map(&f224, 224);
        }),
        Case::new("frame_features_224", None, || {
            let _ = fast.engine.frames(&f224, 1, 224);
        }),
        Case::new("burn_frame_features_224", None, || {
            let _ = net.frame_features(x224.clone()).into_data();
        }),
        Case::new("clip_112_T8", Some("clip_112_T8"), || {
            let _ = fast.forward(clip.clone()).into_data();
        }),
        Case::new("burn_clip_112_T8", Some("clip_112_T8"), || {
            let _ = net.forward(clip.clone()).into_data();
        }),
        Case::new("classify_T8", None, || {
            std::hint::black_box(fast.head.classify(&window));
        }),
        Case::new("burn_classify_T8", None, || {
            let _ = net.classify(feats.clone()).into_data();
        }),
    ];
    if let (Some((config, fast)), Some((frame, clip))) = (&shipped, &shipped_inputs) {
        let (s, t) = (config.image_size, config.frames);
        cases.push(Case::new(format!("shipped_backbone_{s}"), Some(&format!("frame_backbone_{s}")), move || {
            let _ = fast.engine.feature_map(frame, s);
        }));
        cases.push(Case::new(format!("shipped_frame_features_{s}"), None, move || {
            let _ = fast.engine.frames(frame, 1, s);
        }));
        cases.push(Case::new(format!("shipped_clip_{s}_T{t}"), Some(&format!("clip_{s}_T{t}")), move || {
            let _ = fast.forward(clip.clone()).into_data();
        }));
    }

    // The anchors named by the cases, each timed once a round.
    let anchors: std::collections::BTreeSet<String> = cases.iter().filter_map(|c| c.anchor.clone()).collect();
    let mut ort = match m.ort.as_str() {
        "none" => None,
        script => {
            say("loading ONNX Runtime (anchors) …");
            let files: Vec<PathBuf> = anchors
                .iter()
                .filter_map(|name| m.anchors.iter().map(|d| d.join(format!("{name}.onnx"))).find(|p| p.is_file()))
                .collect();
            Some(Ort::start(Path::new(script), &files, common.threads, m.warmup))
        }
    };
    for c in &mut cases {
        for _ in 0..m.warmup {
            (c.run)();
        }
    }
    let rounds = m.rounds.max(1);
    let per_round = m.runs.div_ceil(rounds).max(1);
    for round in 0..rounds {
        say(&format!("round {}/{rounds} …", round + 1));
        for c in &mut cases {
            c.time(per_round);
            std::thread::sleep(SETTLE);
        }
        if let Some(Ok(o)) = &mut ort {
            for a in &anchors {
                // Each side's threads spin for a few ms after their work (our helpers 3 ms,
                // ONNX Runtime's pool likewise): let them park before the other side runs.
                std::thread::sleep(SETTLE);
                let timed = o.time(a, per_round);
                std::thread::sleep(SETTLE);
                if let Err(e) = timed {
                    ort = Some(Err(e));
                    break;
                }
            }
        }
    }

    let timings: Vec<Timing> = cases.iter().map(|c| Timing::of(&c.name, c.ms.clone())).collect();
    let ort_ok = ort.as_ref().and_then(|r| r.as_ref().ok());
    let ort_timings: Vec<Timing> =
        ort_ok.map(|o| o.ms.iter().map(|(k, v)| Timing::of(k, v.clone())).collect()).unwrap_or_default();
    // Each round's ratio of medians, then their median: the two sides of a round ran seconds
    // apart, so a load that comes and goes cancels out of it.
    let median = |v: &[f64]| percentile(&sorted(v.to_vec()), 0.5);
    let ratios: serde_json::Map<String, serde_json::Value> = cases
        .iter()
        .filter_map(|c| {
            let name = c.anchor.as_ref()?;
            let theirs = ort_ok?.ms.get(name)?;
            let per_round: Vec<f64> =
                c.ms.chunks(per_round)
                    .zip(theirs.chunks(per_round))
                    .map(|(ours, theirs)| median(ours) / median(theirs))
                    .collect();
            Some((format!("{}_vs_ort_{name}", c.name), median(&per_round).into()))
        })
        .collect();
    if common.json {
        let v = serde_json::json!({
            "threads": common.threads,
            "rounds": rounds,
            "folded_bn": !m.unfolded,
            "facepilot": timings,
            "onnxruntime": ort_timings,
            "onnxruntime_version": ort_ok.map(|o| o.version.clone()),
            "onnxruntime_error": ort.as_ref().and_then(|r| r.as_ref().err()).map(|e| format!("{e:#}")),
            "ratio_ours_over_ort": ratios,
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "GBA network, batch 1, {} threads, BatchNorm {}, {rounds} rounds alternating with ONNX Runtime",
        common.threads,
        if m.unfolded { "unfolded" } else { "folded" }
    );
    println!("{:<26} {:>10} {:>10}", "case", "median ms", "p90 ms");
    for t in &timings {
        println!("{:<26} {:>10.2} {:>10.2}", t.case, t.median_ms, t.p90_ms);
    }
    match &ort {
        None => {}
        Some(Err(e)) => println!("\nONNX Runtime anchor not run: {e:#}"),
        Some(Ok(o)) => {
            println!("\nONNX Runtime {} (the same rounds)", o.version);
            for t in &ort_timings {
                println!("{:<26} {:>10.2} {:>10.2}", t.case, t.median_ms, t.p90_ms);
            }
            println!("\nours / ONNX Runtime (the median of each round's ratio of medians)");
            for (k, v) in &ratios {
                if let Some(x) = v.as_f64() {
                    println!("{k:<48} {x:>6.2}×");
                }
            }
        }
    }
    Ok(())
}
