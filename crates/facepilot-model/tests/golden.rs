//! Parity with the PyTorch reference. A small width-0.5 case made by the reference lives in the
//! repository (`tests/data/golden-small/`, see its README), so a plain clone tests parity; the
//! full set in `../shared/golden/` (see its `manifest.json`) is an extra check, ignored unless
//! `../shared` is there: `cargo test -- --ignored shared_` runs it.

use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_gestures::NpyArray;
use facepilot_model::GbaConfig;
use facepilot_model::engine::FastGba;
use facepilot_model::gba::Gba;
use facepilot_model::ghostnet::GhostNet;
use facepilot_model::lstm::BiLstm;
use facepilot_model::weights::{TensorFile, load_into};

const TOL: f32 = 1e-4;

/// This crate's folder, read when the test runs: cargo sets it then too, and a build cache shared
/// by two clones may hold a test binary compiled in the other one.
fn manifest_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

/// The repository's small golden case.
fn small(name: &str) -> PathBuf {
    manifest_dir().join("tests/data/golden-small").join(name)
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
    read(&golden(name))
}

fn read(path: &std::path::Path) -> NpyArray {
    NpyArray::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn tensor<const D: usize>(a: &NpyArray, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(a.values.clone(), a.shape.clone()), device)
}

/// Asserts `got` equals the golden array `name` in shape and within `TOL`.
fn assert_close<const D: usize>(what: &str, got: Tensor<D>, name: &str) {
    assert_matches(what, got, &npy(name));
}

/// Asserts `got` equals `want` in shape and within `TOL`; a non-finite value on either side fails.
fn assert_matches<const D: usize>(what: &str, got: Tensor<D>, want: &NpyArray) {
    assert_eq!(got.dims().to_vec(), want.shape, "{what}: shape");
    let got: Vec<f32> = got.into_data().convert::<f32>().try_into_vec().unwrap();
    if let Some((i, a, b)) = worst_mismatch(&got, &want.values, TOL) {
        panic!("{what}: |diff| {:e} at {i} (got {a}, want {b}), over {TOL:e} or not finite", (a - b).abs());
    }
}

/// The first pair further apart than `tol`, or not both finite (a NaN compares false to
/// everything, so it is caught explicitly); `None` when all match.
fn worst_mismatch(got: &[f32], want: &[f32], tol: f32) -> Option<(usize, f32, f32)> {
    if got.len() != want.len() {
        return Some((got.len().min(want.len()), f32::NAN, f32::NAN));
    }
    got.iter().zip(want).enumerate().find_map(|(i, (&a, &b))| {
        let ok = a.is_finite() && b.is_finite() && (a - b).abs() <= tol;
        (!ok).then_some((i, a, b))
    })
}

#[test]
fn a_nan_or_a_length_mismatch_never_passes_for_equal() {
    assert_eq!(worst_mismatch(&[1.0, 2.0], &[1.0, 2.00001], 1e-4), None);
    assert_eq!(worst_mismatch(&[1.0, 2.0], &[1.0, 2.1], 1e-4).map(|m| m.0), Some(1));
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert!(worst_mismatch(&[bad], &[0.0], 1e-4).is_some(), "{bad} in ours");
        assert!(worst_mismatch(&[0.0], &[bad], 1e-4).is_some(), "{bad} in theirs");
        assert!(worst_mismatch(&[bad], &[bad], 1e-4).is_some(), "{bad} on both sides");
    }
    assert!(worst_mismatch(&[0.0], &[0.0, 1.0], 1e-4).is_some());
}

#[test]
fn the_small_reference_case_matches_logits_and_frame_features() {
    let device = Device::flex();
    let (config, net) = Gba::load(&small("weights.safetensors"), &device).unwrap();
    assert_eq!((config.num_classes, config.width), (11, 0.5));
    let input = read(&small("input.npy"));
    assert_eq!(input.shape, [1, 4, 3, 64, 64]);
    let clip = tensor::<5>(&input, &device);
    let logits = read(&small("logits.npy"));
    let features = read(&small("frame_features.npy"));
    assert_matches("logits", net.forward(clip.clone()), &logits);
    assert_matches("folded logits", net.clone().fold().forward(clip.clone()), &logits);
    let frames = clip.clone().reshape([4, 3, 64, 64]);
    assert_matches("frame features", net.frame_features(frames.clone()), &features);
    // The inference engine: the same features and logits.
    let fast = FastGba::new(&net);
    assert_matches("engine frame features", fast.engine.frame_features(frames), &features);
    assert_matches("engine logits", fast.forward(clip), &logits);
}

#[test]
#[ignore = "needs ../shared"]
fn shared_whole_network_and_every_intermediate_match() {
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
#[ignore = "needs ../shared"]
fn shared_bare_backbone_matches() {
    let device = Device::flex();
    let mut bb = GhostNet::new(1.0, &device);
    let file = TensorFile::read(&golden("ghostnet_100_backbone.safetensors")).unwrap();
    load_into(&mut bb, "", file, &device).unwrap();
    let x = tensor::<4>(&npy("backbone_input.npy"), &device);
    assert_close("backbone fmap", bb.forward(x.clone()), "backbone_fmap.npy");
    assert_close("folded backbone fmap", bb.fold().forward(x), "backbone_fmap.npy");
}

#[test]
#[ignore = "needs ../shared"]
fn shared_bare_bilstm_matches_batch_1_and_2() {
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
    let src = small("weights.safetensors");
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
