//! `facepilot info`: parameters and MACs from the layer shapes.

use anyhow::Result;
use clap::Args;
use facepilot_model::{Gba, GbaConfig, MacCounts, ParamCounts};

use super::Common;

/// Arguments of `facepilot info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// GhostNet width multiplier (0.5, 1.0, 1.3).
    #[arg(long, default_value_t = 1.0)]
    width: f64,
    /// Input side in pixels.
    #[arg(long, default_value_t = 224)]
    size: usize,
    /// Frames per clip (T).
    #[arg(long, default_value_t = 8)]
    frames: usize,
    /// Output classes.
    #[arg(long, default_value_t = 10)]
    classes: usize,
    #[command(flatten)]
    common: Common,
}

/// Runs `facepilot info`.
pub fn run(a: InfoArgs) -> Result<()> {
    a.common.apply();
    let config =
        GbaConfig::new().with_width(a.width).with_num_classes(a.classes).with_image_size(a.size).with_frames(a.frames);
    config.validate().map_err(anyhow::Error::msg)?;
    let net = Gba::new(&config, &facepilot_model::infer::cpu())?;
    let params = ParamCounts::of(&net);
    let macs = MacCounts::of(&config, a.size, a.frames);
    if a.common.json {
        let v = serde_json::json!({
            "width": a.width, "size": a.size, "frames": a.frames, "classes": a.classes,
            "params": params, "macs": macs,
        });
        println!("{v}");
        return Ok(());
    }
    println!("GBA network, width {}, {} classes, {}×{} input, T = {}", a.width, a.classes, a.size, a.size, a.frames);
    println!();
    println!("{:<16} {:>12}", "part", "parameters");
    for (name, n) in [
        ("backbone", params.backbone),
        ("spatial_attn", params.spatial_attn),
        ("proj", params.proj),
        ("lstm", params.lstm),
        ("temporal_attn", params.temporal_attn),
        ("fc", params.fc),
        ("total", params.total),
    ] {
        println!("{name:<16} {:>12}", group(n as u64));
    }
    println!();
    println!("{:<28} {:>14} {:>10}", "multiply-adds", "MACs", "");
    for (name, n) in [
        ("backbone, per frame", macs.backbone_per_frame),
        ("frame_features, per frame", macs.features_per_frame),
        ("classify, per window", macs.classify_per_clip),
        ("whole clip", macs.per_clip),
    ] {
        println!("{name:<28} {:>14} {:>10}", group(n), human(n));
    }
    Ok(())
}

/// 1234567 → "1,234,567".
fn group(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// 138_600_000 → "138.6 M".
fn human(n: u64) -> String {
    let v = n as f64;
    if v >= 1e9 {
        format!("{:.3} G", v / 1e9)
    } else if v >= 1e6 {
        format!("{:.1} M", v / 1e6)
    } else {
        format!("{:.1} k", v / 1e3)
    }
}
