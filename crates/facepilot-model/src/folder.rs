//! Model folders, as `train` writes them and `models/default` ships: the weights
//! (`model.safetensors`, or training's `best.safetensors`) with `config.json` beside them.

use std::path::{Path, PathBuf};

use crate::error::{ModelError, Result};
use burn::config::Config;

use crate::weights::{StoredTensor, TensorFile};
use crate::{Gba, GbaConfig};

/// The weights file of a model folder (or `model` itself when it is a file).
pub fn weights_of(model: &Path) -> Result<PathBuf> {
    if model.is_file() {
        return Ok(model.to_path_buf());
    }
    let missing = |message: &str| ModelError::Folder { path: model.to_path_buf(), message: message.into() };
    if !model.is_dir() {
        return Err(missing("no such model folder or weights file"));
    }
    for name in ["model.safetensors", "best.safetensors"] {
        let p = model.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(missing("no model.safetensors or best.safetensors in it"))
}

/// Loads a model folder (or a weights file): its config and network, in validation mode on the
/// plain CPU device.
pub fn load(model: &Path) -> Result<(GbaConfig, Gba)> {
    let weights = weights_of(model)?;
    Gba::load(&weights, &crate::infer::cpu()).map_err(|e| ModelError::Load { path: weights, cause: Box::new(e) })
}

/// The network a model folder's config names as its partner ([`GbaConfig::partner`]), with the
/// share of the fused reading it gets.
pub struct Partner {
    /// The partner's own config (its input, its views).
    pub config: GbaConfig,
    /// Its network.
    pub net: Gba,
    /// Its share of the fused log-probabilities ([`GbaConfig::partner_share`]).
    pub weight: f32,
    /// The fused reading's gain ([`GbaConfig::partner_gain`]).
    pub gain: f32,
}

/// Loads the partner that `config`, the config of the model at `model`, names (a folder beside
/// its weights), checked to read the same windows of the same crops into the same classes;
/// `None` when it names none.
pub fn load_partner(model: &Path, config: &GbaConfig) -> Result<Option<Partner>> {
    let Some(name) = &config.partner else { return Ok(None) };
    let dir = beside(model, name);
    let (partner, net) = load(&dir)?;
    let bad = |message: String| ModelError::Folder { path: dir.clone(), message };
    if partner.partner.is_some() {
        return Err(bad("a partner may not have a partner of its own".into()));
    }
    if partner.classes() != config.classes() {
        return Err(bad(format!(
            "its classes ({}) are not its model's ({})",
            partner.classes().join(", "),
            config.classes().join(", ")
        )));
    }
    let window = |c: &GbaConfig| (c.image_size, c.frames, c.frame_stride);
    if window(&partner) != window(config) {
        return Err(bad(format!(
            "it reads {}² crops, {} frames {} apart; its model {}², {} frames {} apart",
            partner.image_size,
            partner.frames,
            partner.frame_stride,
            config.image_size,
            config.frames,
            config.frame_stride
        )));
    }
    Ok(Some(Partner { config: partner, net, weight: config.partner_share(), gain: config.partner_gain() }))
}

/// Copies the partner that `config` (the config of the model at `model`) names, if any, into
/// the model folder `out` under the same name, so that a model written there from this one
/// (its network changed, the partner as it was) finds it.
pub fn copy_partner(model: &Path, config: &GbaConfig, out: &Path) -> Result<()> {
    let Some(name) = &config.partner else { return Ok(()) };
    let (from, to) = (beside(model, name), out.join(name));
    let weights = weights_of(&from)?;
    std::fs::create_dir_all(&to).map_err(|source| ModelError::Io { path: to.clone(), source })?;
    for (src, dst) in [(weights, to.join("model.safetensors")), (from.join("config.json"), to.join("config.json"))] {
        std::fs::copy(&src, &dst).map_err(|source| ModelError::Io { path: src.clone(), source })?;
    }
    Ok(())
}

/// The folder `name` in the model folder `model` (beside the weights file, when it is one).
fn beside(model: &Path, name: &str) -> PathBuf {
    let home = if model.is_file() { model.parent().unwrap_or(Path::new(".")) } else { model };
    home.join(name)
}

/// Writes `model`'s network with the classes `extra` added after its own to `weights` (and its
/// `config.json` beside it), and returns that config. Each new class's classifier row and bias
/// are `rows[i]` when given (e.g. imprinted from the class's examples); otherwise a copy of
/// `neutral`'s (else the first class's), its bias 1.5 lower, so that the widened network first
/// reads as the old one and a new class only rises once training shows it.
pub fn with_new_classes(
    model: &Path,
    extra: &[String],
    rows: Option<&[(Vec<f32>, f32)]>,
    weights: &Path,
) -> Result<GbaConfig> {
    let source = weights_of(model)?;
    let bad = |message: String| ModelError::Folder { path: source.clone(), message };
    let (config, _) = load(model)?;
    let mut names = config.classes();
    if let Some(dup) = extra.iter().find(|e| names.contains(e)) {
        return Err(bad(format!("the model already has a class {dup:?}")));
    }
    let mut file = TensorFile::read(&source)?;
    let base = names.iter().position(|c| c == "neutral").unwrap_or(0);
    let k = config.num_classes;
    if rows.is_some_and(|r| r.len() != extra.len()) {
        return Err(bad(format!("{} classifier rows for {} new classes", rows.map_or(0, <[_]>::len), extra.len())));
    }
    // `pick(i, old_row)`: new class i's values of this tensor.
    let grow = |file: &mut TensorFile, name: &str, pick: &dyn Fn(usize, &[f32]) -> Vec<f32>| -> Result<()> {
        let Some(StoredTensor::Float { shape, values }) = file.tensors.get_mut(name) else {
            return Err(bad(format!("no float tensor {name}")));
        };
        if shape.first() != Some(&k) {
            return Err(bad(format!("{name} has shape {shape:?}, not {k} classes")));
        }
        let per: usize = shape[1..].iter().product();
        let old: Vec<f32> = values[base * per..(base + 1) * per].to_vec();
        for i in 0..extra.len() {
            let row = pick(i, &old);
            if row.len() != per {
                return Err(bad(format!("a new row of {name} has {} values, not {per}", row.len())));
            }
            values.extend_from_slice(&row);
        }
        shape[0] = k + extra.len();
        Ok(())
    };
    grow(&mut file, "fc.weight", &|i, old| rows.map_or_else(|| old.to_vec(), |r| r[i].0.clone()))?;
    grow(&mut file, "fc.bias", &|i, old| vec![rows.map_or(old[0] - 1.5, |r| r[i].1)])?;
    names.extend(extra.iter().cloned());
    // A partner reads the old classes only: the widened network goes alone.
    let widened = GbaConfig { num_classes: names.len(), class_names: names, ..config.without_partner() };
    file.write(weights)?;
    let cfg = weights.with_file_name("config.json");
    widened.save(&cfg).map_err(|source| ModelError::Io { path: cfg, source })?;
    Ok(widened)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_names_its_weights_or_what_is_missing() {
        let dir = tempfile::tempdir().unwrap();
        let e = weights_of(&dir.path().join("nope")).unwrap_err().to_string();
        assert!(e.contains("no such model folder"), "{e}");
        let e = weights_of(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no model.safetensors or best.safetensors"), "{e}");
        std::fs::write(dir.path().join("best.safetensors"), b"x").unwrap();
        assert_eq!(weights_of(dir.path()).unwrap(), dir.path().join("best.safetensors"));
        std::fs::write(dir.path().join("model.safetensors"), b"x").unwrap();
        assert_eq!(weights_of(dir.path()).unwrap(), dir.path().join("model.safetensors"));
        let e = load(dir.path()).unwrap_err().to_string();
        assert!(e.starts_with("loading ") && e.contains("model.safetensors"), "{e}");
    }

    #[test]
    fn a_partner_is_loaded_beside_its_model_and_must_read_the_same_windows() {
        let dir = tempfile::tempdir().unwrap();
        let device = crate::infer::cpu();
        let base = GbaConfig { width: 0.5, image_size: 32, frames: 2, ..GbaConfig::new() };
        let save = |rel: &str, config: &GbaConfig| {
            let path = dir.path().join(rel).join("model.safetensors");
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            Gba::new(config, &device).unwrap().save(config, &path).unwrap();
        };
        let main = GbaConfig { partner: Some("mesh".into()), ..base.clone() };
        save("m", &main);
        let model = dir.path().join("m");
        let e = load_partner(&model, &main).err().unwrap().to_string();
        assert!(e.contains("no such model folder"), "{e}");
        save("m/mesh", &GbaConfig { input: Some(crate::INPUT_LUMA_MESH.into()), ..base.clone() });
        let p = load_partner(&model, &main).unwrap().expect("the config names one");
        assert_eq!((p.weight, p.gain, p.config.luma_mesh()), (0.5, 1.0, true));
        // Copied beside a model written from this one, it is found there.
        let copy = dir.path().join("copy");
        copy_partner(&model, &main, &copy).unwrap();
        assert!(load_partner(&copy, &main).unwrap().unwrap().config.luma_mesh());
        copy_partner(&model, &base, &dir.path().join("none")).unwrap();
        assert!(!dir.path().join("none").exists(), "nothing to copy without a partner");
        // Named from the weights file too; none without `partner`.
        let shared = GbaConfig { partner_weight: Some(0.25), partner_gain: Some(1.5), ..main.clone() };
        let p = load_partner(&model.join("model.safetensors"), &shared).unwrap().unwrap();
        assert_eq!((p.weight, p.gain), (0.25, 1.5));
        assert!(load_partner(&model, &base).unwrap().is_none());
        for (bad, says) in [
            (GbaConfig { frames: 3, ..base.clone() }, "2 frames"),
            (GbaConfig { num_classes: 10, ..base.clone() }, "classes"),
            (GbaConfig { partner: Some("x".into()), ..base.clone() }, "partner of its own"),
        ] {
            save("m/mesh", &bad);
            let e = load_partner(&model, &main).err().unwrap().to_string();
            assert!(e.contains(says), "{e}");
        }
        for (weight, ok) in [(0.5, true), (0.0, false), (1.0, false), (f32::NAN, false)] {
            let c = GbaConfig { partner_weight: Some(weight), ..main.clone() };
            assert_eq!(c.validate().is_ok(), ok, "{weight}");
        }
        for (gain, ok) in [(1.5, true), (0.0, false), (-1.0, false), (f32::INFINITY, false), (f32::NAN, false)] {
            let c = GbaConfig { partner_gain: Some(gain), ..main.clone() };
            assert_eq!(c.validate().is_ok(), ok, "{gain}");
        }
        assert!(GbaConfig { partner: Some(" ".into()), ..base }.validate().is_err());
    }

    #[test]
    fn a_new_class_leaves_the_old_ones_as_they_were() {
        use burn::tensor::{Tensor, TensorData};
        let dir = tempfile::tempdir().unwrap();
        let config = GbaConfig { width: 0.5, image_size: 32, frames: 2, ..GbaConfig::new() };
        let device = crate::infer::cpu();
        let net = Gba::new(&config, &device).unwrap();
        let old = dir.path().join("old/model.safetensors");
        std::fs::create_dir_all(old.parent().unwrap()).unwrap();
        net.save(&config, &old).unwrap();
        let new = dir.path().join("new/model.safetensors");
        std::fs::create_dir_all(new.parent().unwrap()).unwrap();
        let widened = with_new_classes(&old, &["eyes_closed".into()], None, &new).unwrap();
        assert_eq!(widened.num_classes, 12);
        assert_eq!(widened.classes()[11], "eyes_closed");
        let (cfg, wide) = load(new.parent().unwrap()).unwrap();
        assert_eq!(cfg, widened);
        let x: Vec<f32> = (0..2 * 3 * 32 * 32).map(|i| ((i * 37) % 101) as f32 / 101.0 - 0.5).collect();
        let clip = || Tensor::<5>::from_data(TensorData::new(x.clone(), [1, 2, 3, 32, 32]), &device);
        let a = crate::infer::values(net.forward(clip()));
        let b = crate::infer::values(wide.forward(clip()));
        assert_eq!(b.len(), 12);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
        }
        assert!((b[11] - (b[0] - 1.5)).abs() < 1e-4, "the new class starts as neutral, 1.5 lower");
        let e = with_new_classes(&old, &["smile".into()], None, &new).unwrap_err().to_string();
        assert!(e.contains("already has a class \"smile\""), "{e}");
        // Given rows are the new class's.
        let row = (vec![0.5f32; 256], 0.25f32);
        with_new_classes(&old, &["eyes_closed".into()], Some(std::slice::from_ref(&row)), &new).unwrap();
        let file = TensorFile::read(&new).unwrap();
        let Some(StoredTensor::Float { shape, values }) = file.tensors.get("fc.bias") else { panic!() };
        assert_eq!((shape.as_slice(), values[11]), ([12].as_slice(), 0.25));
        let e = with_new_classes(&old, &["a".into(), "b".into()], Some(std::slice::from_ref(&row)), &new).unwrap_err();
        assert!(e.to_string().contains("1 classifier rows for 2 new classes"), "{e}");
    }
}
