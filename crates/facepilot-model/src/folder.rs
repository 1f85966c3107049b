//! Model folders, as `train` writes them and `models/default` ships: the weights
//! (`model.safetensors`, or training's `best.safetensors`) with `config.json` beside them.

use std::path::{Path, PathBuf};

use crate::error::{ModelError, Result};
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
}
