//! Weights that do not fit the network are clear errors naming the tensor, never panics.

use std::path::Path;

use burn::prelude::*;
use facepilot_model::gba::Gba;
use facepilot_model::weights::{StoredTensor, TensorFile};
use facepilot_model::{GbaConfig, ModelError};

fn small() -> (GbaConfig, Gba) {
    let cfg = GbaConfig::new().with_width(0.5).with_num_classes(4).with_proj_dim(32).with_hidden(16).with_attn_dim(8);
    let net = Gba::new(&cfg, &Device::flex()).unwrap();
    (cfg, net)
}

/// Writes the network's tensors after `edit`, without a config.json.
fn write_edited(dir: &Path, edit: impl FnOnce(&mut TensorFile)) -> std::path::PathBuf {
    let (cfg, net) = small();
    let p = dir.join("w.safetensors");
    net.save(&cfg, &p).unwrap();
    let mut f = TensorFile::read(&p).unwrap();
    edit(&mut f);
    f.write(&p).unwrap();
    p
}

fn load_err(p: &Path) -> String {
    match Gba::load(p, &Device::flex()) {
        Ok(_) => panic!("loading {} should fail", p.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_missing_tensor_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_edited(dir.path(), |f| {
        f.tensors.remove("backbone.blocks.3.0.se.conv_reduce.weight");
    });
    let e = load_err(&p);
    assert!(e.contains("missing tensor `backbone.blocks.3.0.se.conv_reduce.weight`"), "{e}");
}

#[test]
fn an_extra_tensor_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_edited(dir.path(), |f| {
        f.tensors.insert("fc.extra".into(), StoredTensor::Float { shape: vec![1], values: vec![0.0] });
    });
    let e = load_err(&p);
    assert!(e.contains("unexpected tensor `fc.extra`"), "{e}");
}

#[test]
fn a_wrongly_shaped_tensor_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_edited(dir.path(), |f| {
        f.tensors.insert(
            "backbone.blocks.1.0.conv_dw.weight".into(),
            StoredTensor::Float { shape: vec![2, 1, 3, 3], values: vec![0.0; 18] },
        );
    });
    let e = load_err(&p);
    assert!(e.contains("tensor `backbone.blocks.1.0.conv_dw.weight` has shape [2, 1, 3, 3]"), "{e}");
}

#[test]
fn a_config_json_that_disagrees_with_the_tensors_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, net) = small();
    let p = dir.path().join("w.safetensors");
    net.save(&cfg, &p).unwrap();
    cfg.clone().with_num_classes(9).save(dir.path().join("config.json")).unwrap();
    let e = load_err(&p);
    assert!(e.contains("tensor `fc.weight` has shape [4, 32], expected [9, 32]"), "{e}");
}

#[test]
fn truncated_and_missing_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_edited(dir.path(), |_| {});
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_err(&p);
    assert!(e.contains("not a valid safetensors file"), "{e}");
    let e = load_err(&dir.path().join("nope.safetensors"));
    assert!(e.contains("nope.safetensors"), "{e}");
    assert!(matches!(Gba::load(&dir.path().join("nope.safetensors"), &Device::flex()), Err(ModelError::Io { .. })));
}

#[test]
fn a_file_without_the_shape_tensors_cannot_infer_a_config() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_edited(dir.path(), |f| {
        f.tensors.remove("fc.weight");
    });
    let e = load_err(&p);
    assert!(e.contains("missing tensor `fc.weight`"), "{e}");
}
