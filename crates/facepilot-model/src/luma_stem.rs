//! Starting a luminance-and-mesh network ([`crate::INPUT_LUMA_MESH`]) from an RGB one: the
//! backbone's first convolution is the only tensor whose meaning changes with the input.
//!
//! A grey pixel of level `L` reaches an RGB network as `(L − mᶜ)/sᶜ` in every channel, and the
//! luma network's first channel as `(L − m₀)/s₀`. Giving channel 0 the weights `Σᶜ Wᶜ·s₀/sᶜ`
//! makes the converted network answer a crop's luminance as the RGB one answers its grey image
//! (up to a constant that the following BatchNorm's statistics absorb); the mesh's two channels
//! start at zero, so before fine-tuning they change nothing and fine-tuning teaches them.

use facepilot_gestures::STD;

use crate::weights::{StoredTensor, TensorFile};

/// The stem's weight tensor (timm's name).
pub const STEM: &str = "backbone.conv_stem.weight";

/// Converts an RGB network's weights, in place, into a luma-and-mesh network's starting point.
pub fn rgb_to_luma_mesh(file: &mut TensorFile) -> Result<(), String> {
    let Some(StoredTensor::Float { shape, values }) = file.tensors.get_mut(STEM) else {
        return Err(format!("no float tensor `{STEM}`: not a GBA network's weights"));
    };
    let [out, 3, kh, kw] = shape[..] else {
        return Err(format!("`{STEM}` has shape {shape:?}, not [out, 3, kh, kw]"));
    };
    let k = kh * kw;
    for o in 0..out {
        let w = &mut values[o * 3 * k..(o + 1) * 3 * k];
        for j in 0..k {
            let luma: f32 = (0..3).map(|c| w[c * k + j] * STD[0] / STD[c]).sum();
            w[j] = luma;
            w[k + j] = 0.0;
            w[2 * k + j] = 0.0;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grey_answer_moves_into_the_first_channel() {
        let mut f = TensorFile::default();
        let values: Vec<f32> = (0..2 * 3 * 4).map(|i| i as f32).collect();
        f.tensors.insert(STEM.into(), StoredTensor::Float { shape: vec![2, 3, 2, 2], values });
        rgb_to_luma_mesh(&mut f).unwrap();
        let Some(StoredTensor::Float { values, .. }) = f.tensors.get(STEM) else { panic!() };
        // Output 0, tap 0: weights 0, 4, 8 over the channels.
        let want = 0.0 + 4.0 * STD[0] / STD[1] + 8.0 * STD[0] / STD[2];
        assert!((values[0] - want).abs() < 1e-5, "{}", values[0]);
        assert!(values[4..12].iter().all(|&v| v == 0.0));
        assert!(values[12] > 0.0 && values[16..24].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn other_files_are_named_not_converted() {
        let mut f = TensorFile::default();
        assert!(rgb_to_luma_mesh(&mut f).unwrap_err().contains(STEM));
        f.tensors.insert(STEM.into(), StoredTensor::Float { shape: vec![2, 1, 3, 3], values: vec![0.0; 18] });
        assert!(rgb_to_luma_mesh(&mut f).unwrap_err().contains("shape"));
    }
}
