//! GhostNet v1's building blocks: the ghost module, squeeze-excite and the ghost bottleneck
//! (timm `ghostnet.py`, `GhostModule`/`GhostBottleneck` with `SqueezeExcite`).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, relu6};

use crate::config::{BlockSpec, make_divisible};
use crate::conv_bn::{ConvBn, ConvBnSpec};
use crate::weights::{Named, TensorIo, join};

/// Ghost module: a 1×1 conv makes half the channels, a cheap depthwise 3×3 makes the rest.
#[derive(Module, Debug)]
pub struct GhostModule {
    /// 1×1 conv + BN (+ ReLU): `primary_conv`.
    pub primary: ConvBn,
    /// Depthwise 3×3 conv + BN (+ ReLU) on the primary output: `cheap_operation`.
    pub cheap: ConvBn,
    /// Channels kept from the concatenation.
    pub out_chs: usize,
}

impl GhostModule {
    /// `in_chs → out_chs`, ratio 2, ReLU on both halves when `relu`.
    pub fn new(in_chs: usize, out_chs: usize, relu: bool, device: &Device) -> Self {
        let init = out_chs.div_ceil(2);
        Self {
            primary: ConvBnSpec::dense(in_chs, init, 1, 1, relu).init(device),
            cheap: ConvBnSpec::depthwise(init, init, 3, 1, relu).init(device),
            out_chs,
        }
    }

    /// # Shapes
    /// - `x`: `[N, in, H, W]` → `[N, out, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x1 = self.primary.forward(x);
        let x2 = self.cheap.forward(x1.clone());
        let y = Tensor::cat(vec![x1, x2], 1); // [N, 2·init, H, W]
        if y.dims()[1] == self.out_chs { y } else { y.narrow(1, 0, self.out_chs) }
    }

    /// Folds both BatchNorms.
    pub fn fold(self) -> Self {
        Self { primary: self.primary.fold(), cheap: self.cheap.fold(), out_chs: self.out_chs }
    }

    /// The two convolutions' shapes.
    pub fn specs(in_chs: usize, out_chs: usize, relu: bool) -> [ConvBnSpec; 2] {
        let init = out_chs.div_ceil(2);
        [ConvBnSpec::dense(in_chs, init, 1, 1, relu), ConvBnSpec::depthwise(init, init, 3, 1, relu)]
    }
}

impl Named for GhostModule {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.primary.walk(&join(prefix, "primary_conv"), io);
        self.cheap.walk(&join(prefix, "cheap_operation"), io);
    }
}

/// Squeeze-excite with timm's hard sigmoid gate, `relu6(x + 3) / 6`.
#[derive(Module, Debug)]
pub struct SqueezeExcite {
    /// 1×1 conv C → C·ratio (bias): `conv_reduce`.
    pub reduce: Conv2d,
    /// 1×1 conv back to C (bias): `conv_expand`.
    pub expand: Conv2d,
}

impl SqueezeExcite {
    /// Reduced channels for `chs` at `ratio` (rounded to 4, as timm).
    pub fn reduced(chs: usize, ratio: f64) -> usize {
        make_divisible(chs as f64 * ratio, 4)
    }

    /// Builds it with PyTorch's default initialisation.
    pub fn new(chs: usize, ratio: f64, device: &Device) -> Self {
        let rd = Self::reduced(chs, ratio);
        Self {
            reduce: Conv2dConfig::new([chs, rd], [1, 1]).init(device),
            expand: Conv2dConfig::new([rd, chs], [1, 1]).init(device),
        }
    }

    /// # Shapes
    /// - `x`: `[N, C, H, W]` → same, scaled per channel
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [n, c, h, w] = x.dims();
        let pooled = x.clone().reshape([n, c, h * w]).mean_dim(2).reshape([n, c, 1, 1]);
        let s = relu(self.reduce.forward(pooled));
        let gate = relu6(self.expand.forward(s).add_scalar(3.0)).div_scalar(6.0); // [N, C, 1, 1]
        x * gate
    }
}

impl Named for SqueezeExcite {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        let r = join(prefix, "conv_reduce");
        let e = join(prefix, "conv_expand");
        io.param(&join(&r, "weight"), &mut self.reduce.weight);
        if let Some(b) = &mut self.reduce.bias {
            io.param(&join(&r, "bias"), b);
        }
        io.param(&join(&e, "weight"), &mut self.expand.weight);
        if let Some(b) = &mut self.expand.bias {
            io.param(&join(&e, "bias"), b);
        }
    }
}

/// The shortcut of a bottleneck that changes shape: depthwise k×k (stride) + BN, 1×1 + BN.
#[derive(Module, Debug)]
pub struct Shortcut {
    /// `shortcut.0` / `shortcut.1`.
    pub dw: ConvBn,
    /// `shortcut.2` / `shortcut.3`.
    pub pw: ConvBn,
}

/// Ghost bottleneck: ghost (ReLU) → [depthwise stride 2 + BN] → [SE] → ghost (linear) + shortcut.
#[derive(Module, Debug)]
pub struct GhostBottleneck {
    /// Expanding ghost module.
    pub ghost1: GhostModule,
    /// Depthwise stride-2 conv + BN, in strided blocks.
    pub conv_dw: Option<ConvBn>,
    /// Squeeze-excite, where the table asks for it.
    pub se: Option<SqueezeExcite>,
    /// Projecting ghost module (no activation).
    pub ghost2: GhostModule,
    /// Identity when `None`.
    pub shortcut: Option<Shortcut>,
}

/// Channel sizes of a bottleneck at a width.
#[derive(Debug, Clone, Copy)]
pub struct BottleneckDims {
    /// Input channels.
    pub in_chs: usize,
    /// Expanded channels.
    pub mid_chs: usize,
    /// Output channels.
    pub out_chs: usize,
    /// The table row.
    pub spec: BlockSpec,
}

impl BottleneckDims {
    /// The dims of `spec` at `width`, after a block with `in_chs` outputs.
    pub fn new(spec: BlockSpec, in_chs: usize, width: f64) -> Self {
        Self {
            in_chs,
            mid_chs: make_divisible(spec.expansion as f64 * width, 4),
            out_chs: make_divisible(spec.out as f64 * width, 4),
            spec,
        }
    }

    fn conv_dw(&self) -> Option<ConvBnSpec> {
        (self.spec.stride > 1)
            .then(|| ConvBnSpec::depthwise(self.mid_chs, self.mid_chs, self.spec.kernel, self.spec.stride, false))
    }

    fn shortcut(&self) -> Option<[ConvBnSpec; 2]> {
        (self.in_chs != self.out_chs || self.spec.stride != 1).then(|| {
            [
                ConvBnSpec::depthwise(self.in_chs, self.in_chs, self.spec.kernel, self.spec.stride, false),
                ConvBnSpec::dense(self.in_chs, self.out_chs, 1, 1, false),
            ]
        })
    }

    /// Multiply-adds for an `h × w` input, with the output size.
    pub fn macs(&self, h: usize, w: usize) -> (u64, usize, usize) {
        let mut total = 0;
        let (mut hh, mut ww) = (h, w);
        for s in GhostModule::specs(self.in_chs, self.mid_chs, true) {
            total += s.macs(hh, ww).0;
        }
        if let Some(dw) = self.conv_dw() {
            let (m, ho, wo) = dw.macs(hh, ww);
            total += m;
            (hh, ww) = (ho, wo);
        }
        if self.spec.se_ratio > 0.0 {
            let rd = SqueezeExcite::reduced(self.mid_chs, self.spec.se_ratio) as u64;
            total += 2 * rd * self.mid_chs as u64;
        }
        for s in GhostModule::specs(self.mid_chs, self.out_chs, false) {
            total += s.macs(hh, ww).0;
        }
        if let Some([dw, pw]) = self.shortcut() {
            let (m, ho, wo) = dw.macs(h, w);
            total += m + pw.macs(ho, wo).0;
        }
        (total, hh, ww)
    }
}

impl GhostBottleneck {
    /// Builds a bottleneck with PyTorch's default initialisation.
    pub fn new(d: BottleneckDims, device: &Device) -> Self {
        Self {
            ghost1: GhostModule::new(d.in_chs, d.mid_chs, true, device),
            conv_dw: d.conv_dw().map(|s| s.init(device)),
            se: (d.spec.se_ratio > 0.0).then(|| SqueezeExcite::new(d.mid_chs, d.spec.se_ratio, device)),
            ghost2: GhostModule::new(d.mid_chs, d.out_chs, false, device),
            shortcut: d.shortcut().map(|[dw, pw]| Shortcut { dw: dw.init(device), pw: pw.init(device) }),
        }
    }

    /// # Shapes
    /// - `x`: `[N, in, H, W]` → `[N, out, H/stride, W/stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let residual = match &self.shortcut {
            None => x.clone(),
            Some(s) => s.pw.forward(s.dw.forward(x.clone())),
        };
        let mut y = self.ghost1.forward(x); // [N, mid, H, W]
        if let Some(dw) = &self.conv_dw {
            y = dw.forward(y); // [N, mid, H/2, W/2]
        }
        if let Some(se) = &self.se {
            y = se.forward(y);
        }
        self.ghost2.forward(y) + residual // [N, out, H/s, W/s]
    }

    /// Folds every BatchNorm into its convolution.
    pub fn fold(self) -> Self {
        Self {
            ghost1: self.ghost1.fold(),
            conv_dw: self.conv_dw.map(ConvBn::fold),
            se: self.se,
            ghost2: self.ghost2.fold(),
            shortcut: self.shortcut.map(|s| Shortcut { dw: s.dw.fold(), pw: s.pw.fold() }),
        }
    }
}

impl Named for GhostBottleneck {
    fn walk<V: TensorIo>(&mut self, prefix: &str, io: &mut V) {
        self.ghost1.walk(&join(prefix, "ghost1"), io);
        if let Some(dw) = &mut self.conv_dw {
            dw.walk_as(&join(prefix, "conv_dw"), &join(prefix, "bn_dw"), io);
        }
        if let Some(se) = &mut self.se {
            se.walk(&join(prefix, "se"), io);
        }
        self.ghost2.walk(&join(prefix, "ghost2"), io);
        if let Some(s) = &mut self.shortcut {
            let p = join(prefix, "shortcut");
            s.dw.walk_as(&join(&p, "0"), &join(&p, "1"), io);
            s.pw.walk_as(&join(&p, "2"), &join(&p, "3"), io);
        }
    }
}
