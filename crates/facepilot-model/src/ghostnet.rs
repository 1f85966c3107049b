//! The GhostNet v1 backbone, timm's `ghostnet_100.forward_features` (stem … `blocks.9`).

use burn::module::Module;
use burn::prelude::*;

use crate::config::{GHOSTNET_STAGES, feature_channels, stem_channels};
use crate::conv_bn::{ConvBn, ConvBnSpec};
use crate::ghost::{BottleneckDims, GhostBottleneck};
use crate::weights::{Named, TensorIo, join};

/// GhostNet's feature extractor: output stride 32, [`feature_channels`] channels.
#[derive(Module, Debug)]
pub struct GhostNet {
    /// `conv_stem` 3×3 stride 2 + `bn1` + ReLU.
    pub stem: ConvBn,
    /// `blocks.0` … `blocks.8`, each a stage of bottlenecks.
    pub stages: Vec<Vec<GhostBottleneck>>,
    /// `blocks.9.0`: 1×1 ConvBnAct to the feature channels.
    pub head: ConvBn,
}

/// The layer shapes of a GhostNet at a width.
#[derive(Debug, Clone)]
pub struct GhostNetDims {
    /// The stem conv.
    pub stem: ConvBnSpec,
    /// Each stage's bottlenecks.
    pub stages: Vec<Vec<BottleneckDims>>,
    /// The final 1×1 ConvBnAct.
    pub head: ConvBnSpec,
}

impl GhostNetDims {
    /// Shapes for a width multiplier (1.0 = `ghostnet_100`).
    pub fn new(width: f64) -> Self {
        let stem_chs = stem_channels(width);
        let mut prev = stem_chs;
        let stages = GHOSTNET_STAGES
            .iter()
            .map(|stage| {
                stage
                    .iter()
                    .map(|&spec| {
                        let d = BottleneckDims::new(spec, prev, width);
                        prev = d.out_chs;
                        d
                    })
                    .collect()
            })
            .collect();
        Self {
            stem: ConvBnSpec::dense(3, stem_chs, 3, 2, true),
            stages,
            head: ConvBnSpec::dense(prev, feature_channels(width), 1, 1, true),
        }
    }

    /// Multiply-adds of one `h × w` frame, and the feature-map size.
    pub fn macs(&self, h: usize, w: usize) -> (u64, usize, usize) {
        let (mut total, mut hh, mut ww) = self.stem.macs(h, w);
        for stage in &self.stages {
            for b in stage {
                let (m, ho, wo) = b.macs(hh, ww);
                total += m;
                (hh, ww) = (ho, wo);
            }
        }
        total += self.head.macs(hh, ww).0;
        (total, hh, ww)
    }
}

impl GhostNet {
    /// Builds the backbone with PyTorch's default initialisation.
    pub fn new(width: f64, device: &Device) -> Self {
        let d = GhostNetDims::new(width);
        Self {
            stem: d.stem.init(device),
            stages: d.stages.iter().map(|s| s.iter().map(|&b| GhostBottleneck::new(b, device)).collect()).collect(),
            head: d.head.init(device),
        }
    }

    /// `forward_features`.
    ///
    /// # Shapes
    /// - `x`: `[N, 3, S, S]` (ImageNet-normalised) → `[N, C, S/32, S/32]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = self.stem.forward(x); // [N, 16, S/2, S/2]
        for stage in &self.stages {
            for block in stage {
                x = block.forward(x);
            }
        }
        self.head.forward(x) // [N, 960, S/32, S/32]
    }

    /// Folds every BatchNorm into its convolution, for inference.
    pub fn fold(self) -> Self {
        Self {
            stem: self.stem.fold(),
            stages: self.stages.into_iter().map(|s| s.into_iter().map(GhostBottleneck::fold).collect()).collect(),
            head: self.head.fold(),
        }
    }
}

impl Named for GhostNet {
    /// timm names: `conv_stem`, `bn1`, `blocks.{i}.{j}.…`, `blocks.9.0.conv`/`bn1`.
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.stem.walk_as(&join(prefix, "conv_stem"), &join(prefix, "bn1"), io);
        let blocks = join(prefix, "blocks");
        for (i, stage) in self.stages.iter_mut().enumerate() {
            for (j, block) in stage.iter_mut().enumerate() {
                block.walk(&format!("{blocks}.{i}.{j}"), io);
            }
        }
        let head = format!("{blocks}.{}.0", self.stages.len());
        self.head.walk_as(&join(&head, "conv"), &join(&head, "bn1"), io);
    }
}
