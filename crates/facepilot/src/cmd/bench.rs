//! `facepilot bench`: measured speed, with ONNX Runtime timed in the same run as the anchor.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use burn::prelude::*;
use clap::{Args, Subcommand};
use facepilot_demo::stats::{percentile, sorted};
use facepilot_model::engine::FastGba;
use facepilot_model::infer::cpu;
use facepilot_model::{Gba, GbaConfig};
use serde::Serialize;

use super::Common;

/// Arguments of `facepilot bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
    #[command(flatten)]
    common: Common,
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// The GBA network at batch 1: per-frame features, a clip, classify alone.
    Model(ModelBench),
    /// The command link on loopback: round trip p50/p99 and commands per second.
    Link(LinkBench),
    /// The simulator headless with N robots driving: speed as a multiple of real time.
    Sim(SimBench),
    /// The real-time recognizer per frame (face, crop, features, classify, events).
    Pipeline(super::bench_live::PipelineBench),
    /// The face detector on synthetic frames: found rate, IoU with the true crop, time.
    Detector(super::bench_live::DetectorBench),
    /// Training throughput (clips/s) beside the PyTorch reference's.
    Train(super::bench_live::TrainBench),
    /// The link under faults: 3 robots × 4 clients, clients killed, connections stalled, UDP
    /// datagrams dropped, malformed frames; every command accounted for.
    LinkFaults(super::bench_faults::FaultBench),
}

#[derive(Args, Debug)]
struct LinkBench {
    /// Sequential commands timed for the round trip.
    #[arg(long, default_value_t = 2000)]
    commands: usize,
    /// Commands in flight at once for the throughput run.
    #[arg(long, default_value_t = 20000)]
    burst: usize,
    /// UDP instead of TCP.
    #[arg(long)]
    udp: bool,
}

#[derive(Args, Debug)]
struct SimBench {
    /// Robots driving around.
    #[arg(long, default_value_t = 4)]
    robots: usize,
    /// Simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
}

#[derive(Args, Debug)]
struct ModelBench {
    /// Timed runs per case.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Untimed warm-up runs per case.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// ONNX Runtime anchor script (needs `pip install onnxruntime numpy`); `none` to skip.
    #[arg(long, default_value = "../shared/anchors/ort_bench.py")]
    ort: String,
    /// Time burn's network without folding BatchNorm into the convolutions.
    #[arg(long)]
    unfolded: bool,
}

/// One timed case.
#[derive(Debug, Serialize)]
struct Timing {
    case: String,
    median_ms: f64,
    p90_ms: f64,
    runs: usize,
}

fn time(case: &str, runs: usize, warmup: usize, mut f: impl FnMut()) -> Timing {
    for _ in 0..warmup {
        f();
    }
    let ms = sorted(
        (0..runs.max(1))
            .map(|_| {
                let t0 = Instant::now();
                f();
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    );
    Timing { case: case.into(), median_ms: percentile(&ms, 0.5), p90_ms: percentile(&ms, 0.9), runs: ms.len() }
}

/// Runs `facepilot bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    a.common.apply();
    match a.what {
        BenchWhat::Model(m) => bench_model(m, &a.common),
        BenchWhat::Link(l) => bench_link(l, &a.common),
        BenchWhat::Sim(b) => bench_sim(b, &a.common),
        BenchWhat::Pipeline(b) => super::bench_live::pipeline(b, &a.common),
        BenchWhat::Detector(b) => super::bench_live::detector(b, &a.common),
        BenchWhat::Train(b) => super::bench_live::train(b, &a.common),
        BenchWhat::LinkFaults(b) => super::bench_faults::run(b, &a.common),
    }
}

fn bench_model(m: ModelBench, common: &Common) -> Result<()> {
    let device = cpu();
    let config = GbaConfig::new().with_num_classes(10);
    let net = Gba::new(&config, &device)?;
    let net = if m.unfolded { net } else { net.fold() };
    let say = |s: &str| {
        if !common.quiet && !common.json {
            eprintln!("{s}");
        }
    };
    let rand = |shape: Vec<usize>| -> Vec<f32> {
        // A fixed pseudo-random input (xorshift), so every run times the same numbers.
        let n: usize = shape.iter().product();
        let mut s = 0x9E3779B97F4A7C15u64;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    };
    let t4 =
        |s: usize| Tensor::<4>::from_data(burn::tensor::TensorData::new(rand(vec![1, 3, s, s]), [1, 3, s, s]), &device);
    let fast = FastGba::new(&net).with_threads(common.threads);
    let mut timings = Vec::new();
    for s in [112usize, 224] {
        say(&format!("timing backbone and frame_features at {s}×{s} …"));
        let x = t4(s);
        let frame = rand(vec![1, 3, s, s]);
        timings.push(time(&format!("backbone_{s}"), m.runs, m.warmup, || {
            let _ = fast.engine.feature_map(&frame, s);
        }));
        timings.push(time(&format!("frame_features_{s}"), m.runs, m.warmup, || {
            let _ = fast.engine.frames(&frame, 1, s);
        }));
        timings.push(time(&format!("burn_frame_features_{s}"), m.runs, m.warmup, || {
            let _ = net.frame_features(x.clone()).into_data();
        }));
    }
    say("timing a 112×112 T = 8 clip …");
    let clip = Tensor::<5>::from_data(
        burn::tensor::TensorData::new(rand(vec![1, 8, 3, 112, 112]), [1, 8, 3, 112, 112]),
        &device,
    );
    timings.push(time("clip_112_T8", m.runs, m.warmup, || {
        let _ = fast.forward(clip.clone()).into_data();
    }));
    timings.push(time("burn_clip_112_T8", m.runs, m.warmup, || {
        let _ = net.forward(clip.clone()).into_data();
    }));
    say("timing classify alone …");
    let feats = Tensor::<3>::from_data(burn::tensor::TensorData::new(rand(vec![1, 8, 256]), [1, 8, 256]), &device);
    timings.push(time("classify_T8", m.runs, m.warmup, || {
        let _ = net.classify(feats.clone()).into_data();
    }));

    let ort = if m.ort == "none" {
        None
    } else {
        say("timing ONNX Runtime (anchor) …");
        Some(run_ort(&PathBuf::from(&m.ort), common.threads, m.runs, m.warmup))
    };
    let ort_ok = ort.as_ref().and_then(|r| r.as_ref().ok());
    let ratio = |ours: &str, theirs: &str| -> Option<f64> {
        let o = timings.iter().find(|t| t.case == ours)?.median_ms;
        let r = ort_ok?.get(theirs)?.get("median_ms")?.as_f64()?;
        Some(o / r)
    };
    let ratios = serde_json::json!({
        "backbone_112_vs_ort_frame_backbone_112": ratio("backbone_112", "frame_backbone_112"),
        "clip_112_T8_vs_ort_clip_112_T8": ratio("clip_112_T8", "clip_112_T8"),
        "burn_clip_112_T8_vs_ort_clip_112_T8": ratio("burn_clip_112_T8", "clip_112_T8"),
    });
    if common.json {
        let v = serde_json::json!({
            "threads": common.threads,
            "folded_bn": !m.unfolded,
            "facepilot": timings,
            "onnxruntime": ort_ok,
            "onnxruntime_error": ort.as_ref().and_then(|r| r.as_ref().err()).map(|e| format!("{e:#}")),
            "ratio_ours_over_ort": ratios,
        });
        println!("{v}");
        return Ok(());
    }
    println!(
        "GBA network, batch 1, {} threads, BatchNorm {}",
        common.threads,
        if m.unfolded { "unfolded" } else { "folded" }
    );
    println!("{:<22} {:>10} {:>10}", "case", "median ms", "p90 ms");
    for t in &timings {
        println!("{:<22} {:>10.2} {:>10.2}", t.case, t.median_ms, t.p90_ms);
    }
    match &ort {
        None => {}
        Some(Err(e)) => println!("\nONNX Runtime anchor not run: {e:#}"),
        Some(Ok(r)) => {
            println!("\nONNX Runtime (same run)");
            for (k, v) in r.as_object().into_iter().flatten() {
                let med = v.get("median_ms").and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
                println!("{k:<22} {med:>10.2}");
            }
            println!("\nours / ONNX Runtime (median)");
            for (k, v) in ratios.as_object().into_iter().flatten() {
                if let Some(x) = v.as_f64() {
                    println!("{k:<40} {x:>6.2}×");
                }
            }
        }
    }
    Ok(())
}

/// Runs the ONNX Runtime anchor script and returns its JSON.
fn run_ort(script: &PathBuf, threads: usize, runs: usize, warmup: usize) -> Result<serde_json::Value> {
    anyhow::ensure!(script.is_file(), "{} not found (pass --ort PATH or --ort none)", script.display());
    let out = std::process::Command::new("python3")
        .arg(script)
        .args([
            "--threads",
            &threads.to_string(),
            "--runs",
            &runs.to_string(),
            "--warmup",
            &warmup.to_string(),
            "--json",
        ])
        .output()
        .context("starting python3")?;
    anyhow::ensure!(
        out.status.success(),
        "{} failed (pip install onnxruntime numpy?): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or("");
    serde_json::from_str(line).with_context(|| format!("parsing the anchor's output: {text}"))
}

fn bench_link(l: LinkBench, common: &Common) -> Result<()> {
    use facepilot_protocol::server::ServerConfig;
    use facepilot_protocol::{Client, ClientConfig, ClientEvent, Command};
    use facepilot_sim::{Arena, World};
    use std::time::Duration;
    super::runtime()?.block_on(async {
        let names = vec!["r0".to_string()];
        let mut cfg = ServerConfig::new(names.clone());
        cfg.udp = l.udp;
        let sim = facepilot_sim::server::start(World::new(Arena::standard(), &names), cfg).await?;
        let mut cc = ClientConfig::new(format!("127.0.0.1:{}", sim.server.ports[0].tcp), "bench", "r0");
        cc.udp = l.udp;
        cc.resend_after = Duration::from_millis(500); // re-sends only for real losses
        let mut client = Client::start(cc);
        while !matches!(client.next_event().await, Some(ClientEvent::Connected(_))) {}
        // Round trip: one command at a time (RC is accepted armed or not), as the client
        // measures it (sent → ack).
        let mut rt = Vec::with_capacity(l.commands);
        for _ in 0..l.commands {
            client.send(Command::RotateCamera, None, None);
            loop {
                match client.next_event().await {
                    Some(ClientEvent::Ack { round_trip_us, .. }) => {
                        rt.push(round_trip_us as f64 / 1e3);
                        break;
                    }
                    Some(_) => {}
                    None => anyhow::bail!("client stopped"),
                }
            }
        }
        rt.sort_by(f64::total_cmp);
        // Throughput: a burst in flight, until every ack is back.
        // A window bounds what is in flight: a UDP burst larger than the socket buffers would
        // measure drops, not the link.
        let window = if l.udp { 64 } else { l.burst };
        let t0 = Instant::now();
        let (mut sent, mut acked, mut dropped) = (0, 0, 0);
        while acked + dropped < l.burst {
            while sent < l.burst && sent - acked - dropped < window {
                client.send(Command::RotateCamera, None, None);
                sent += 1;
            }
            match tokio::time::timeout(Duration::from_secs(30), client.next_event()).await {
                Ok(Some(ClientEvent::Ack { .. })) => acked += 1,
                Ok(Some(ClientEvent::Dropped { .. })) => dropped += 1,
                Ok(Some(_)) => {}
                _ => anyhow::bail!("only {acked} of {} acks came back", l.burst),
            }
        }
        let per_s = l.burst as f64 / t0.elapsed().as_secs_f64();
        drop(client);
        sim.shutdown().await;
        let (p50, p99) = (percentile(&rt, 0.5), percentile(&rt, 0.99));
        if common.json {
            println!(
                "{}",
                serde_json::json!({
                    "transport": if l.udp { "udp" } else { "tcp" },
                    "round_trip_ms": {"p50": p50, "p99": p99, "samples": rt.len()},
                    "commands_per_s": per_s,
                    "lost": dropped,
                })
            );
        } else {
            println!(
                "command link on loopback ({}), {} sequential + {} in flight",
                if l.udp { "UDP" } else { "TCP" },
                l.commands,
                l.burst
            );
            println!("round trip (sent → ack)  p50 {p50:.3} ms   p99 {p99:.3} ms");
            println!("throughput               {per_s:.0} commands/s ({dropped} given up)");
        }
        Ok(())
    })
}

fn bench_sim(b: SimBench, common: &Common) -> Result<()> {
    use facepilot_protocol::Command;
    use facepilot_sim::{Arena, World};
    let names: Vec<String> = (0..b.robots).map(|i| format!("r{i}")).collect();
    let mut world = World::new(Arena::with_course("gates").map_err(anyhow::Error::msg)?, &names);
    for i in 0..b.robots {
        world.execute(i, Command::Arm).map_err(anyhow::Error::msg)?;
        world.execute(i, Command::Forward).map_err(anyhow::Error::msg)?;
    }
    let steps = (b.seconds * facepilot_sim::world::STEP_HZ) as usize;
    let t0 = Instant::now();
    for s in 0..steps {
        // Keep them busy: feed the watchdog, and turn now and then so they roam and collide.
        if s % 12 == 0 {
            for i in 0..b.robots {
                world.alive(i);
            }
        }
        if s % 240 == 0 {
            for i in 0..b.robots {
                let _ = world.execute(i, if (s / 240 + i) % 2 == 0 { Command::TurnLeft } else { Command::TurnRight });
            }
        }
        world.step();
    }
    let wall = t0.elapsed().as_secs_f64();
    let factor = b.seconds / wall;
    if common.json {
        println!(
            "{}",
            serde_json::json!({"robots": b.robots, "sim_seconds": b.seconds, "wall_seconds": wall, "real_time_factor": factor, "step_us": wall * 1e6 / steps as f64})
        );
    } else {
        println!(
            "simulator, {} robots, {} simulated s in {:.3} s: {factor:.0}× real time ({:.1} µs per 120 Hz step)",
            b.robots,
            b.seconds,
            wall,
            wall * 1e6 / steps as f64
        );
    }
    Ok(())
}
