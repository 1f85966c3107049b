//! Times training steps at a few settings (random clips): `cargo run --release --example step_time`.
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_model::infer::cpu;
use facepilot_model::{Gba, GbaConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let width: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(1.0);
    let size: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(112);
    let batch: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(8);
    let t = 8;
    let device = cpu().autodiff();
    let config = GbaConfig::new().with_width(width).with_image_size(size);
    let mut model = Gba::new(&config, &device).unwrap().train();
    let ce = CrossEntropyLossConfig::new().init(&device);
    let mut optim = AdamConfig::new().init();
    let n = batch * t * 3 * size * size;
    for i in 0..6 {
        let t0 = Instant::now();
        let x = Tensor::<5>::from_data(TensorData::new(vec![0.1f32; n], [batch, t, 3, size, size]), &device);
        let y = Tensor::<1, Int>::from_data(TensorData::new(vec![1i64; batch], [batch]), &device);
        let loss = ce.forward(model.forward(x), y);
        let g = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, g);
        println!("width {width} size {size} batch {batch}: step {i} {:.0} ms", t0.elapsed().as_secs_f64() * 1e3);
    }
}
