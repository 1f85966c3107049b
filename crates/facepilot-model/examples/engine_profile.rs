//! Runs the inference engine on 112×112 frames in a loop, for a profiler:
//! `perf record cargo run --release -p facepilot-model --example engine_profile -- 2000 1`
//! (iterations, threads, and optionally frames per call: `-- 500 2 8` times a T = 8 clip's frames).

use facepilot_model::engine::FrameEngine;
use facepilot_model::{Gba, GbaConfig};

fn main() {
    let mut args = std::env::args().skip(1);
    let iters: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let batch: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1).max(1);
    facepilot_model::infer::set_threads(threads);
    let net = Gba::new(&GbaConfig::new(), &facepilot_model::infer::cpu()).expect("config");
    let engine = FrameEngine::new(&net).with_threads(threads);
    let frame: Vec<f32> = (0..batch * 3 * 112 * 112).map(|i| ((i * 7919) % 255) as f32 / 128.0 - 1.0).collect();
    let t0 = std::time::Instant::now();
    for _ in 0..iters {
        std::hint::black_box(engine.frames(&frame, batch, 112));
    }
    println!("{:.3} ms per call of {batch} frame(s)", t0.elapsed().as_secs_f64() * 1e3 / iters as f64);
}
