//! `facepilot bench`: measured speed, with ONNX Runtime timed in the same run as the anchor.

use std::time::Instant;

use anyhow::Result;
use clap::{Args, Subcommand};
use facepilot_demo::stats::percentile;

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
    Model(super::bench_model::ModelBench),
    /// The command link on loopback: round trip p50/p99 and commands per second.
    Link(LinkBench),
    /// The simulator headless with N robots driving: speed as a multiple of real time.
    Sim(SimBench),
    /// The real-time recognizer per frame (face, crop, features, classify, events).
    Pipeline(super::bench_live::PipelineBench),
    /// The face detector on synthetic frames: found rate, IoU with the true crop, time; and the
    /// face mesh's time on each crop found.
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

/// Runs `facepilot bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    a.common.apply();
    match a.what {
        BenchWhat::Model(m) => super::bench_model::run(m, &a.common),
        BenchWhat::Link(l) => bench_link(l, &a.common),
        BenchWhat::Sim(b) => bench_sim(b, &a.common),
        BenchWhat::Pipeline(b) => super::bench_live::pipeline(b, &a.common),
        BenchWhat::Detector(b) => super::bench_live::detector(b, &a.common),
        BenchWhat::Train(b) => super::bench_live::train(b, &a.common),
        BenchWhat::LinkFaults(b) => super::bench_faults::run(b, &a.common),
    }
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
