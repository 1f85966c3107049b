//! `facepilot predict`: the network on a `.npy` clip, for checks against other implementations.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use facepilot_gestures::NpyArray;
use facepilot_model::Gba;
use facepilot_model::infer::{cpu, predict, softmax_row};

use super::Common;

/// Arguments of `facepilot predict`.
#[derive(Args, Debug)]
pub struct PredictArgs {
    /// Weights (safetensors, PyTorch names); `config.json` beside it is used if present.
    #[arg(long)]
    weights: PathBuf,
    /// Clip as .npy float32 (B, T, 3, S, S), ImageNet-normalised.
    #[arg(long)]
    clip: PathBuf,
    #[command(flatten)]
    common: Common,
}

/// Runs `facepilot predict`.
pub fn run(a: PredictArgs) -> Result<()> {
    a.common.apply();
    let device = cpu();
    let (config, net) = Gba::load(&a.weights, &device).with_context(|| format!("loading {}", a.weights.display()))?;
    let clip = NpyArray::read(&a.clip)?;
    let logits = predict(&net.fold(), clip.values, &clip.shape, &device)
        .with_context(|| format!("running on {}", a.clip.display()))?;
    let probs: Vec<Vec<f32>> = logits.iter().map(|r| softmax_row(r)).collect();
    let classes = config.classes();
    if a.common.json {
        let v = serde_json::json!({ "logits": logits, "probabilities": probs, "classes": classes });
        println!("{v}");
        return Ok(());
    }
    for (b, (l, p)) in logits.iter().zip(&probs).enumerate() {
        let best = p.iter().enumerate().fold(0, |m, (i, &x)| if x > p[m] { i } else { m });
        println!("clip {b}: {} ({:.1}%)", classes[best], 100.0 * p[best]);
        for (i, name) in classes.iter().enumerate() {
            println!("  {name:<16} logit {:>9.5}  p {:>7.4}", l[i], p[i]);
        }
    }
    Ok(())
}
