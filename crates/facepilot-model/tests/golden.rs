//! Parity with the PyTorch reference: `shared/golden/` (see its `manifest.json`).

use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_model::engine::FastGba;
use facepilot_model::gba::Gba;
use facepilot_model::ghostnet::GhostNet;
use facepilot_model::lstm::BiLstm;
use facepilot_model::weights::{TensorFile, load_into};
use facepilot_model::{GbaConfig, NpyArray};

const TOL: f32 = 1e-4;

/// This crate's folder, read when the test runs: cargo sets it then too, and a build cache shared
/// by two clones may hold a test binary compiled in the other one.
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

/// `shared/golden`, beside the repository (or `$FACEPILOT_SHARED/golden`).
fn golden(name: &str) -> PathBuf {
    let shared = std::env::var_os("FACEPILOT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest_dir().join("../../../shared"));
    let p = shared.join("golden").join(name);
    assert!(p.is_file(), "golden file {} is missing: these tests need ../shared/golden", p.display());
    p
}

fn npy(name: &str) -> NpyArray {
    NpyArray::read(&golden(name)).unwrap()
}

fn tensor<const D: usize>(a: &NpyArray, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(a.values.clone(), a.shape.clone()), device)
}

/// Asserts `got` equals the golden array `name` in shape and within `TOL`.
fn assert_close<const D: usize>(what: &str, got: Tensor<D>, name: &str) {
    let want = npy(name);
    assert_eq!(got.dims().to_vec(), want.shape, "{what}: shape");
    let got: Vec<f32> = got.into_data().convert::<f32>().try_into_vec().unwrap();
    let (i, diff) = got
        .iter()
        .zip(&want.values)
        .map(|(a, b)| (a - b).abs())
        .enumerate()
        .fold((0, 0.0f32), |m, (i, d)| if d > m.1 { (i, d) } else { m });
    assert!(diff <= TOL, "{what}: max |diff| {diff:e} at {i} (got {}, want {})", got[i], want.values[i]);
}

#[test]
fn whole_network_and_every_intermediate_match() {
    let device = Device::flex();
    let (config, net) = Gba::load(&golden("gba_112_T8.safetensors"), &device).unwrap();
    assert_eq!(config.num_classes, 10);
    assert_eq!(config.width, 1.0);
    let clip = tensor::<5>(&npy("gba_input.npy"), &device);
    let trace = net.forward_trace(clip.clone());
    assert_close("fmap", trace.fmap, "gba_dbg_fmap.npy");
    assert_close("spatial attention", trace.spatial_attn, "gba_dbg_spatial_attn.npy");
    assert_close("pooled", trace.pooled, "gba_dbg_pooled.npy");
    assert_close("projection", trace.proj, "gba_dbg_proj.npy");
    assert_close("lstm output", trace.lstm_out, "gba_dbg_lstm_out.npy");
    assert_close("temporal attention", trace.alpha, "gba_dbg_alpha.npy");
    assert_close("context", trace.context, "gba_dbg_context.npy");
    assert_close("logits", trace.logits, "gba_logits.npy");
    // The composed entry points give the same logits, and so does the BN-folded network.
    assert_close("forward()", net.forward(clip.clone()), "gba_logits.npy");
    assert_close("folded forward()", net.clone().fold().forward(clip.clone()), "gba_logits.npy");
    // The inference engine reproduces the feature map and the logits.
    let fast = FastGba::new(&net);
    let [b, t, c, h, w] = clip.dims();
    let frames: Vec<f32> = clip.clone().reshape([b * t, c, h, w]).into_data().convert::<f32>().try_into_vec().unwrap();
    let mut fmaps = Vec::new();
    for f in frames.chunks_exact(c * h * w) {
        fmaps.extend(fast.engine.feature_map(f, h).0);
    }
    let fmap = Tensor::<4>::from_data(TensorData::new(fmaps, [8, 960, 4, 4]), &device);
    assert_close("engine fmap", fmap, "gba_dbg_fmap.npy");
    assert_close("engine forward()", fast.forward(clip.clone()), "gba_logits.npy");
    let one = clip.narrow(1, 0, 1).reshape([1, c, h, w]);
    let single = fast.engine.frame_features(one.clone());
    let diff: f32 = (single - net.frame_features(one)).abs().max().into_scalar::<f32>();
    assert!(diff < TOL, "single-frame engine features differ by {diff}");
}

#[test]
fn bare_backbone_matches() {
    let device = Device::flex();
    let mut bb = GhostNet::new(1.0, &device);
    let file = TensorFile::read(&golden("ghostnet_100_backbone.safetensors")).unwrap();
    load_into(&mut bb, "", file, &device).unwrap();
    let x = tensor::<4>(&npy("backbone_input.npy"), &device);
    assert_close("backbone fmap", bb.forward(x.clone()), "backbone_fmap.npy");
    assert_close("folded backbone fmap", bb.fold().forward(x), "backbone_fmap.npy");
}

#[test]
fn bare_bilstm_matches_batch_1_and_2() {
    let device = Device::flex();
    let mut lstm = BiLstm::new(16, 8, &device);
    let file = TensorFile::read(&golden("lstm_16_8_bidir.safetensors")).unwrap();
    load_into(&mut lstm, "", file, &device).unwrap();
    for suffix in ["", "_b2"] {
        let out = lstm.forward(tensor::<3>(&npy(&format!("lstm_input{suffix}.npy")), &device));
        assert_close("lstm output", out.output, &format!("lstm_output{suffix}.npy"));
        assert_close("lstm h_n", out.h_n, &format!("lstm_h_n{suffix}.npy"));
        assert_close("lstm c_n", out.c_n, &format!("lstm_c_n{suffix}.npy"));
    }
}

#[test]
fn save_then_load_is_exact() {
    let device = Device::flex();
    let src = golden("gba_112_T8.safetensors");
    let (config, net) = Gba::load(&src, &device).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model.safetensors");
    net.save(&config, &out).unwrap();
    // Same names, shapes and values as the PyTorch file, BN counters included.
    let a = TensorFile::read(&src).unwrap();
    let b = TensorFile::read(&out).unwrap();
    assert_eq!(a.tensors.keys().collect::<Vec<_>>(), b.tensors.keys().collect::<Vec<_>>());
    for (k, va) in &a.tensors {
        assert_eq!(format!("{va:?}"), format!("{:?}", b.tensors[k]), "tensor {k}");
    }
    let (config2, _) = Gba::load(&out, &device).unwrap();
    assert_eq!(config, config2);
}

#[test]
fn config_is_inferred_for_other_widths_and_sizes() {
    let device = Device::flex();
    let cfg = GbaConfig::new().with_width(0.5).with_num_classes(7).with_proj_dim(64).with_hidden(32).with_attn_dim(16);
    let net = Gba::new(&cfg, &device).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.safetensors");
    net.save(&cfg, &out).unwrap();
    std::fs::remove_file(dir.path().join("config.json")).unwrap();
    let (inferred, _) = Gba::load(&out, &device).unwrap();
    assert_eq!(inferred, cfg);
}
