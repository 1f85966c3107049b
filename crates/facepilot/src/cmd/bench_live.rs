//! `facepilot bench pipeline|detector|train`: the real-time path frame by frame, the face
//! detector on synthetic frames (found rate, IoU), and training throughput.

use std::time::Instant;

use anyhow::Result;
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::prelude::*;
use clap::Args;
use facepilot_data::actor::{Actor, Script};
use facepilot_model::infer::cpu;
use facepilot_model::{Gba, GbaConfig};
use facepilot_protocol::bindings::Profile;
use facepilot_train::step::descend;
use facepilot_vision::face::{FaceBox, FaceFinder};
use facepilot_vision::face_mesh::FaceMesh;
use facepilot_vision::source::SyntheticSource;
use facepilot_vision::{FaceMode, FrameSource, Pace, Pipeline};
use serde_json::json;

use super::Common;
use facepilot_demo::stats::{percentile, sorted};

/// `bench pipeline`.
#[derive(Args, Debug)]
pub struct PipelineBench {
    /// Frames per face mode.
    #[arg(long, default_value_t = 600)]
    frames: u64,
    /// The model folder.
    #[arg(long, default_value = "models/default")]
    model: std::path::PathBuf,
}

/// `bench detector`.
#[derive(Args, Debug)]
pub struct DetectorBench {
    /// Synthetic subjects.
    #[arg(long, default_value_t = 20)]
    subjects: u64,
    /// Camera frame side.
    #[arg(long, default_value_t = 160)]
    size: usize,
}

/// `bench train`.
#[derive(Args, Debug)]
pub struct TrainBench {
    /// Timed steps per setting (after one warm-up step).
    #[arg(long, default_value_t = 4)]
    steps: usize,
}

/// Frames through the whole recognizer, as fast as they come.
pub fn pipeline(b: PipelineBench, common: &Common) -> Result<()> {
    facepilot_model::infer::set_threads(1);
    let (config, net) = facepilot_model::folder::load(&b.model)?;
    let partner = facepilot_model::folder::load_partner(&b.model, &config)?;
    let profile = Profile::default();
    let script = Script::random(b.frames as f32 / 30.0, 3);
    let mut rows = Vec::new();
    for (name, mode) in [("true face box", FaceMode::Truth), ("face front end (BlazeFace)", FaceMode::Detector)] {
        let mut p = Pipeline::new(config.clone(), &net, &profile, mode)
            .and_then(|p| p.with_partner(partner.as_ref()))
            .map_err(anyhow::Error::msg)?;
        let mut src = SyntheticSource::new(90_010, 5, &script, b.frames as f32 / 30.0, 160, Pace::Fast);
        let (mut render, mut proc, mut background_us) = (Vec::new(), Vec::new(), 0u64);
        let t0 = Instant::now();
        loop {
            let r0 = Instant::now();
            let Some(f) = src.next_frame()? else { break };
            render.push(r0.elapsed().as_secs_f64() * 1e3);
            let mut out = p.process(&f);
            p.frame_done(&f, &mut out);
            proc.push(out.processing_us as f64 / 1e3);
            background_us += out.background_us;
        }
        let wall = t0.elapsed().as_secs_f64();
        let n = proc.len();
        let sum: f64 = proc.iter().sum();
        let (proc, render) = (sorted(proc), sorted(render));
        rows.push(json!({
            "case": name, "frames": n,
            "recognizer_ms": {"p50": percentile(&proc, 0.5), "p99": percentile(&proc, 0.99), "mean": sum / n as f64},
            "render_ms": {"p50": percentile(&render, 0.5)},
            "recognizer_max_fps": 1e3 * n as f64 / sum,
            "end_to_end_fps": n as f64 / wall,
            // The extra views' worker (flip_average, zoom_view) counts too.
            "core_share_at_30fps": (sum + background_us as f64 / 1e3) / n as f64 * 30.0 / 1e3,
        }));
    }
    // classify alone (the per-frame clip head, on the engine as the recognizer runs it, and on
    // burn), to weigh classifying every frame.
    let head = facepilot_model::engine::head::ClipHead::new(&net);
    let window = vec![0.1f32; config.frames * config.proj_dim];
    let feats = Tensor::<3>::from_data(
        burn::tensor::TensorData::new(window.clone(), [1, config.frames, config.proj_dim]),
        &cpu(),
    );
    let timed = |f: &dyn Fn()| {
        let ms = sorted(
            (0..200)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect(),
        );
        json!({"p50": percentile(&ms, 0.5), "p99": percentile(&ms, 0.99)})
    };
    let classify = timed(&|| {
        std::hint::black_box(head.classify(&window));
    });
    let burn_classify = timed(&|| {
        let _ = facepilot_model::infer::values(net.classify(feats.clone()));
    });
    if common.json {
        println!("{}", json!({"cases": rows, "classify_ms": classify, "burn_classify_ms": burn_classify}));
        return Ok(());
    }
    println!(
        "recognizer per frame (crop, features, classify, events) on the loop's thread (the extra views' worker \
         counted in the core share), model {}:",
        b.model.display()
    );
    for r in &rows {
        println!(
            "  {:<26} p50 {:.2} ms  p99 {:.2} ms  → up to {:.0} FPS; {:.0}% of a core at 30 FPS (actor render p50 {:.2} ms)",
            r["case"].as_str().unwrap_or(""),
            r["recognizer_ms"]["p50"].as_f64().unwrap_or(0.0),
            r["recognizer_ms"]["p99"].as_f64().unwrap_or(0.0),
            r["recognizer_max_fps"].as_f64().unwrap_or(0.0),
            100.0 * r["core_share_at_30fps"].as_f64().unwrap_or(0.0),
            r["render_ms"]["p50"].as_f64().unwrap_or(0.0),
        );
    }
    println!(
        "  classify alone (BiLSTM + attention + head on T={}): p50 {:.3} ms, p99 {:.3} ms (on burn: p50 {:.3} ms)",
        config.frames,
        classify["p50"].as_f64().unwrap_or(0.0),
        classify["p99"].as_f64().unwrap_or(0.0),
        burn_classify["p50"].as_f64().unwrap_or(0.0)
    );
    Ok(())
}

/// The face front end on the synthetic actor, frame after frame as a camera gives them: how
/// often it finds the face, how well its crop matches the true (training) crop, what it costs;
/// and, timed apart (it is not in the front end), the face mesh on each crop found.
pub fn detector(b: DetectorBench, common: &Common) -> Result<()> {
    let mut finder = FaceFinder::new(300).map_err(anyhow::Error::msg)?;
    let mut mesh = FaceMesh::new().map_err(anyhow::Error::msg)?;
    let (mut found, mut n, mut ious, mut centre, mut scale, mut ms, mut views) =
        (0usize, 0usize, Vec::new(), Vec::new(), Vec::new(), Vec::new(), 0u64);
    let (mut mesh_ms, mut presence) = (Vec::new(), Vec::new());
    for s in 0..b.subjects {
        let actor = Actor::new(90_100 + s, 1, &Script::random(10.0, s));
        finder.reset();
        for t in 0..300 {
            let (rgb, truth) = actor.frame(t, b.size);
            let t0 = Instant::now();
            let got = finder.find(&rgb, b.size, b.size, t * 33_333);
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            views += u64::from(finder.views);
            n += 1;
            if let Some(f) = got {
                found += 1;
                let (cx, cy, side) = truth.face;
                ious.push(FaceBox::of(f.crop).iou(&FaceBox::square(cx, cy, side)) as f64);
                let (fx, fy) = (f.crop.x + f.crop.side / 2.0, f.crop.y + f.crop.side / 2.0);
                centre.push((((fx - cx).powi(2) + (fy - cy).powi(2)).sqrt() / side) as f64);
                scale.push((f.crop.side / side - 1.0).abs() as f64);
                let t1 = Instant::now();
                let m = mesh.landmarks(&rgb, b.size, b.size, f.crop);
                mesh_ms.push(t1.elapsed().as_secs_f64() * 1e3);
                presence.push(m.map_or(0.0, |m| m.presence as f64));
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (ious, ms_sorted, mesh_sorted) = (sorted(ious), sorted(ms.clone()), sorted(mesh_ms.clone()));
    let v = json!({
        "frames": n, "found": found, "found_rate": found as f64 / n as f64,
        "iou_mean": mean(&ious), "iou_p10": percentile(&ious, 0.1),
        "centre_error_mean": mean(&centre), "scale_error_mean": mean(&scale),
        "ms_mean": mean(&ms), "ms_p50": percentile(&ms_sorted, 0.5), "ms_p99": percentile(&ms_sorted, 0.99),
        "views_per_frame": views as f64 / n.max(1) as f64, "size": b.size,
        "mesh_ms_mean": mean(&mesh_ms), "mesh_ms_p50": percentile(&mesh_sorted, 0.5),
        "mesh_presence_mean": mean(&presence),
    });
    if common.json {
        println!("{v}");
    } else {
        println!(
            "face front end on {n} synthetic {}² frames ({} subjects, 10 s each): found {:.1}%, crop IoU with the true crop mean {:.3} (10th pct {:.3}), centre off by {:.1}% and side by {:.1}% of the side; {:.2} ms mean, {:.2} ms p50, {:.2} ms p99 a frame (detector and alignment, {:.2} detector runs a frame)",
            b.size,
            b.subjects,
            100.0 * v["found_rate"].as_f64().unwrap_or(0.0),
            v["iou_mean"].as_f64().unwrap_or(0.0),
            v["iou_p10"].as_f64().unwrap_or(0.0),
            100.0 * v["centre_error_mean"].as_f64().unwrap_or(0.0),
            100.0 * v["scale_error_mean"].as_f64().unwrap_or(0.0),
            v["ms_mean"].as_f64().unwrap_or(0.0),
            v["ms_p50"].as_f64().unwrap_or(0.0),
            v["ms_p99"].as_f64().unwrap_or(0.0),
            v["views_per_frame"].as_f64().unwrap_or(0.0),
        );
        println!(
            "face mesh (468 points, not in the front end) on each crop found: {:.2} ms mean, {:.2} ms p50; face flag mean {:.3}",
            v["mesh_ms_mean"].as_f64().unwrap_or(0.0),
            v["mesh_ms_p50"].as_f64().unwrap_or(0.0),
            v["mesh_presence_mean"].as_f64().unwrap_or(0.0),
        );
    }
    Ok(())
}

/// Training steps (Adam, cross-entropy, BatchNorm in training mode) at the reference's setting
/// and at the shipped model's, the batch whole and split into shards on threads of their own.
pub fn train(b: TrainBench, common: &Common) -> Result<()> {
    // The reference: a batch of 8 clips × 8 frames × 112² on GhostNet 1.0 in ~706 ms (PyTorch,
    // this machine, ../shared/reference/README.md).
    const TORCH_MS: f64 = 706.0;
    let device = cpu().autodiff();
    let mut rows = Vec::new();
    for (name, width, size, batch, shards) in [
        ("reference (1.0, 112², 8 clips)", 1.0, 112, 8, 1),
        ("reference, 2 shards", 1.0, 112, 8, 2),
        ("shipped (0.5, 80², 16 clips)", 0.5, 80, 16, 1),
        ("shipped, 2 shards", 0.5, 80, 16, 2),
        ("shipped, 4 shards", 0.5, 80, 16, 4),
    ] {
        let config = GbaConfig::new().with_width(width).with_image_size(size);
        let mut model = Gba::new(&config, &device)?.train();
        let mut optim = AdamConfig::new().init();
        let n = batch * 8 * 3 * size * size;
        let mut times = Vec::new();
        for i in 0..=b.steps {
            let t0 = Instant::now();
            let x = vec![0.1f32; n];
            let y = vec![1i64; batch];
            (model, _, _) =
                descend(model, &mut optim, &[], 1e-3, &x, [batch, 8, 3, size, size], &y, shards, |m: &Gba, x| {
                    m.forward(x)
                });
            if i > 0 {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let ms = percentile(&sorted(times), 0.5);
        rows.push(json!({"case": name, "step_ms": ms, "clips_per_s": batch as f64 * 1e3 / ms}));
    }
    let torch = json!({"step_ms": TORCH_MS, "clips_per_s": 8.0 * 1e3 / TORCH_MS});
    if common.json {
        println!("{}", json!({"cases": rows, "pytorch_reference": torch}));
        return Ok(());
    }
    for r in &rows {
        println!(
            "{:<32} step {:>7.0} ms  {:>5.1} clips/s",
            r["case"].as_str().unwrap_or(""),
            r["step_ms"].as_f64().unwrap_or(0.0),
            r["clips_per_s"].as_f64().unwrap_or(0.0)
        );
    }
    let (one, two) = (rows[0]["step_ms"].as_f64().unwrap_or(f64::NAN), rows[1]["step_ms"].as_f64().unwrap_or(f64::NAN));
    println!(
        "PyTorch (reference README, same machine): {TORCH_MS:.0} ms, {:.1} clips/s → burn takes {:.2}× its time, \
         {:.2}× with 2 shards (what `train` does by default)",
        8.0 * 1e3 / TORCH_MS,
        one / TORCH_MS,
        two / TORCH_MS
    );
    Ok(())
}
