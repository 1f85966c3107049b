//! The GhostNet-BiLSTM-Attention network: per-frame features, then a clip classifier.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;

use crate::attention::{SpatialAttention, TemporalAttention};
use crate::config::{GbaConfig, feature_channels, width_from_stem};
use crate::error::{ModelError, Result};
use crate::ghostnet::GhostNet;
use crate::linear::Linear;
use crate::lstm::BiLstm;
use crate::weights::{Named, TensorFile, TensorIo, collect, join, load_into};

/// The GBA network (PyTorch names: `backbone`, `spatial_attn`, `proj`, `lstm`,
/// `temporal_attn`, `fc`).
#[derive(Module, Debug)]
pub struct Gba {
    /// GhostNet `forward_features`.
    pub backbone: GhostNet,
    /// Spatial attention + pooling.
    pub spatial_attn: SpatialAttention,
    /// Linear C → proj_dim.
    pub proj: Linear,
    /// BiLSTM over the frames.
    pub lstm: BiLstm,
    /// Temporal attention.
    pub temporal_attn: TemporalAttention,
    /// Linear 2H → classes.
    pub fc: Linear,
}

/// Every intermediate of one forward pass, for parity tests and inspection.
#[derive(Debug, Clone)]
pub struct GbaTrace {
    /// `[B·T, C, h, w]` backbone feature map.
    pub fmap: Tensor<4>,
    /// `[B·T, 1, h, w]` spatial attention.
    pub spatial_attn: Tensor<4>,
    /// `[B·T, C]` attention-pooled features.
    pub pooled: Tensor<2>,
    /// `[B, T, P]` projected features.
    pub proj: Tensor<3>,
    /// `[B, T, 2H]` BiLSTM output.
    pub lstm_out: Tensor<3>,
    /// `[B, T]` temporal attention.
    pub alpha: Tensor<2>,
    /// `[B, 2H]` context.
    pub context: Tensor<2>,
    /// `[B, K]` logits.
    pub logits: Tensor<2>,
}

impl Gba {
    /// A network with PyTorch's default initialisation.
    pub fn new(config: &GbaConfig, device: &Device) -> Result<Self> {
        config.validate().map_err(ModelError::Config)?;
        let c = feature_channels(config.width);
        Ok(Self {
            backbone: GhostNet::new(config.width, device),
            spatial_attn: SpatialAttention::new(c, device),
            proj: Linear::new(c, config.proj_dim, true, device),
            lstm: BiLstm::new(config.proj_dim, config.hidden, device),
            temporal_attn: TemporalAttention::new(2 * config.hidden, config.attn_dim, device),
            fc: Linear::new(2 * config.hidden, config.num_classes, true, device),
        })
    }

    /// Per-frame features, computed once per frame and reusable by every window.
    ///
    /// # Shapes
    /// - `frames`: `[N, 3, S, S]` → `[N, P]`
    pub fn frame_features(&self, frames: Tensor<4>) -> Tensor<2> {
        let fmap = self.backbone.forward(frames); // [N, C, S/32, S/32]
        let attn = self.spatial_attn.weights(fmap.clone()); // [N, 1, S/32, S/32]
        self.proj.forward(SpatialAttention::pool(fmap, attn)) // [N, P]
    }

    /// Classifies windows of frame features.
    ///
    /// # Shapes
    /// - `features`: `[B, T, P]` → logits `[B, K]`
    pub fn classify(&self, features: Tensor<3>) -> Tensor<2> {
        let h = self.lstm.forward(features).output; // [B, T, 2H]
        let (context, _) = self.temporal_attn.forward(h); // [B, 2H]
        self.fc.forward(context)
    }

    /// The whole network on clips: `classify(frame_features(frames))`.
    ///
    /// # Shapes
    /// - `clip`: `[B, T, 3, S, S]` → logits `[B, K]`
    pub fn forward(&self, clip: Tensor<5>) -> Tensor<2> {
        let [b, t, c, h, w] = clip.dims();
        let feats = self.frame_features(clip.reshape([b * t, c, h, w])); // [B·T, P]
        let p = feats.dims()[1];
        self.classify(feats.reshape([b, t, p]))
    }

    /// [`Gba::forward`], keeping every intermediate.
    pub fn forward_trace(&self, clip: Tensor<5>) -> GbaTrace {
        let [b, t, c, h, w] = clip.dims();
        let fmap = self.backbone.forward(clip.reshape([b * t, c, h, w]));
        let spatial_attn = self.spatial_attn.weights(fmap.clone());
        let pooled = SpatialAttention::pool(fmap.clone(), spatial_attn.clone());
        let proj = self.proj.forward(pooled.clone());
        let p = proj.dims()[1];
        let proj = proj.reshape([b, t, p]);
        let lstm_out = self.lstm.forward(proj.clone()).output;
        let (context, alpha) = self.temporal_attn.forward(lstm_out.clone());
        let logits = self.fc.forward(context.clone());
        GbaTrace { fmap, spatial_attn, pooled, proj, lstm_out, alpha, context, logits }
    }

    /// The same network with every BatchNorm folded into its convolution (inference only).
    pub fn fold(self) -> Self {
        Self { backbone: self.backbone.fold(), ..self }
    }

    /// Loads weights (PyTorch names) from a safetensors file; the config comes from
    /// `config.json` beside it, or is inferred from the tensor shapes.
    pub fn load(weights: &Path, device: &Device) -> Result<(GbaConfig, Self)> {
        let file = TensorFile::read(weights)?;
        let config = match config_path(weights) {
            Some(p) => GbaConfig::load(&p).map_err(|e| ModelError::Config(format!("{}: {e}", p.display())))?,
            None => infer_config(&file)?,
        };
        let net = Self::from_tensors(&config, file, device)?;
        Ok((config, net))
    }

    /// A network of `config` holding the tensors of `file` (PyTorch names).
    pub fn from_tensors(config: &GbaConfig, file: TensorFile, device: &Device) -> Result<Self> {
        let mut net = Self::new(config, device)?;
        load_into(&mut net, "", file, device)?;
        Ok(net)
    }

    /// Saves the weights under PyTorch names, and `config.json` beside them.
    pub fn save(&self, config: &GbaConfig, weights: &Path) -> Result<()> {
        let mut net = self.clone();
        collect(&mut net, "").write(weights)?;
        let cfg = weights.with_file_name("config.json");
        config.save(&cfg).map_err(|source| ModelError::Io { path: cfg, source })
    }

    /// Initialises the backbone from a bare timm GhostNet file (e.g. `ghostnet_100.in1k`);
    /// timm's ImageNet head (`conv_head.*`, `classifier.*`) is ignored.
    pub fn load_backbone(&mut self, weights: &Path, device: &Device) -> Result<()> {
        let mut file = TensorFile::read(weights)?;
        file.tensors.retain(|k, _| !k.starts_with("conv_head.") && !k.starts_with("classifier."));
        load_into(&mut self.backbone, "", file, device)
    }
}

impl Named for Gba {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.backbone.walk(&join(prefix, "backbone"), io);
        self.spatial_attn.walk(&join(prefix, "spatial_attn"), io);
        self.proj.walk(&join(prefix, "proj"), io);
        self.lstm.walk(&join(prefix, "lstm"), io);
        self.temporal_attn.walk(&join(prefix, "temporal_attn"), io);
        self.fc.walk(&join(prefix, "fc"), io);
    }
}

/// `config.json` in the weights' folder, if there is one.
pub fn config_path(weights: &Path) -> Option<PathBuf> {
    let p = weights.with_file_name("config.json");
    p.is_file().then_some(p)
}

/// The config a weights file implies: width from `conv_stem`, classes from `fc`, sizes from
/// `proj`, `lstm` and `temporal_attn`.
pub fn infer_config(file: &TensorFile) -> Result<GbaConfig> {
    let mut problems = Vec::new();
    let mut dim = |name: &str, axis: usize| -> usize {
        match file.shape(name) {
            Some(s) if s.len() > axis => s[axis],
            Some(s) => {
                problems.push(format!("tensor `{name}` has shape {s:?}, too few dimensions"));
                0
            }
            None => {
                problems.push(format!("missing tensor `{name}` (needed to infer the config)"));
                0
            }
        }
    };
    let stem = dim("backbone.conv_stem.weight", 0);
    let num_classes = dim("fc.weight", 0);
    let proj_dim = dim("proj.weight", 0);
    let hidden = dim("lstm.weight_hh_l0", 1);
    let attn_dim = dim("temporal_attn.W.weight", 0);
    if !problems.is_empty() {
        return Err(ModelError::Mismatch { problems });
    }
    let width = width_from_stem(stem).ok_or_else(|| ModelError::Mismatch {
        problems: vec![format!(
            "tensor `backbone.conv_stem.weight` has {stem} output channels: no GhostNet width gives that"
        )],
    })?;
    Ok(GbaConfig::new()
        .with_width(width)
        .with_num_classes(num_classes)
        .with_proj_dim(proj_dim)
        .with_hidden(hidden)
        .with_attn_dim(attn_dim))
}
