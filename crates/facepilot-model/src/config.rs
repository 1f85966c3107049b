//! Hyper-parameters of the GBA network and the GhostNet stage table.

use burn::config::Config;

use crate::infer::{ExtraView, Readout};

/// The gesture classes of DESIGN §2, in id order (`neutral` first): the data crate's list.
pub use facepilot_gestures::CLASSES as GESTURES_11;

/// The single source of the network's hyper-parameters, saved as `config.json` beside weights.
#[derive(Config, Debug, PartialEq)]
pub struct GbaConfig {
    /// GhostNet width multiplier (timm `ghostnet_050/100/130`: 0.5, 1.0, 1.3).
    #[config(default = 1.0)]
    pub width: f64,
    /// Number of output classes.
    #[config(default = 11)]
    pub num_classes: usize,
    /// Size of the per-frame feature after the projection (the `frame_features` width).
    #[config(default = 256)]
    pub proj_dim: usize,
    /// LSTM hidden size per direction.
    #[config(default = 128)]
    pub hidden: usize,
    /// Temporal attention inner size.
    #[config(default = 128)]
    pub attn_dim: usize,
    /// Square input side in pixels the model was trained for.
    #[config(default = 112)]
    pub image_size: usize,
    /// Frames per classified window (T).
    #[config(default = 8)]
    pub frames: usize,
    /// Source frames between two sampled frames of a window (1 = consecutive frames).
    #[config(default = 1)]
    pub frame_stride: usize,
    /// Class names, in logit order; empty means the default names for `num_classes`.
    #[config(default = "Vec::new()")]
    pub class_names: Vec<String>,
    /// Whether inference averages each window's logits with those of its mirror image (the
    /// mirror's `blink_left` and `blink_right` read back as each other): training's flip
    /// augmentation taught the network both views, and their errors are partly independent.
    /// Absent (configs written before it): off. See [`GbaConfig::flips`].
    pub flip_average: Option<bool>,
    /// A zoom factor about the frame's centre (e.g. 1.04): inference also classifies the window
    /// zoomed by it (and, with `flip_average`, its mirror too), averaging every view's logits.
    /// Absent or 1: no zoomed view. See [`GbaConfig::extra_views`].
    pub zoom_view: Option<f32>,
    /// Added to `neutral`'s logit once the views are averaged: a prior for the resting face,
    /// which is what a user shows most of the time, chosen on validation data. Absent: 0.
    pub neutral_bias: Option<f32>,
    /// What the network's three input channels hold: absent, the crop's RGB; `"luma_mesh"`
    /// ([`INPUT_LUMA_MESH`]), the crop's luminance and a face mesh's lines drawn over it
    /// (`facepilot_vision::mesh_input`), an input real and drawn faces share.
    pub input: Option<String>,
    /// For a `"luma_mesh"` model trained on softened luminance (`mesh-input --soften-luma 1
    /// --soften-keep-eyes --soften-radius R`): the blur radius R with which the live path
    /// softens each crop's luminance outside the eyes the same way. Absent: not softened.
    pub soften_luma: Option<usize>,
    /// A second model folder, relative to this one's (e.g. `"mesh"`), whose reading of each
    /// window the live path and `eval` fuse with this network's ([`crate::infer::fuse_rows`]):
    /// a `luma_mesh` network that reads the face mesh's lines, so that a real face's reading
    /// does not rest on pixels that only drawn faces taught. Absent: this network alone.
    pub partner: Option<String>,
    /// The partner's share of the fused log-probabilities, in (0, 1). Absent: 0.5.
    pub partner_weight: Option<f32>,
    /// What the fused log-probabilities are multiplied by before the softmax, above 0: 1 is the
    /// two readings' weighted geometric mean, 2 their product, which two networks that err
    /// apart earn where they agree. Fitted as the gain with the lowest log loss of the fused
    /// reading on drawn validation clips (`facepilot eval`); a gain changes no reading's top
    /// class, only how sure it is against the thresholds. Absent: 1.
    pub partner_gain: Option<f32>,
    /// The range `[low, high]` of the face's mean luma (0–1, the crop's centre) that the live
    /// path and `eval` bring each crop into before this network reads it
    /// (`facepilot_gestures::exposure`): a darker crop brightened to `low` (at most 3×), a
    /// brighter one darkened to `high`, one within it left alone. Our drawn faces lie within
    /// about [0.56, 0.84]; a real face through a dim camera or in the shade does not. Absent:
    /// the crop as it comes. A partner reads the crop by its own config's.
    pub exposure: Option<[f32; 2]>,
}

/// The `input` of a model that reads the crop's luminance and a face mesh's lips, brows and outline.
pub const INPUT_LUMA_MESH: &str = "luma_mesh";

impl GbaConfig {
    /// Class names in logit order: the stored ones, else DESIGN §2's (11 with `neutral`,
    /// 10 without), else `class_<i>`.
    pub fn classes(&self) -> Vec<String> {
        if self.class_names.len() == self.num_classes {
            return self.class_names.clone();
        }
        match self.num_classes {
            11 => GESTURES_11.iter().map(|s| s.to_string()).collect(),
            10 => GESTURES_11[1..].iter().map(|s| s.to_string()).collect(),
            k => (0..k).map(|i| format!("class_{i}")).collect(),
        }
    }

    /// Frames of history one window spans: `(frames - 1) × frame_stride + 1`.
    pub fn window_span(&self) -> usize {
        (self.frames.max(1) - 1) * self.frame_stride + 1
    }

    /// Whether the network reads the luminance-and-mesh input ([`INPUT_LUMA_MESH`]), not RGB.
    pub fn luma_mesh(&self) -> bool {
        self.input.as_deref() == Some(INPUT_LUMA_MESH)
    }

    /// The partner's share of the fused reading (`partner_weight`, else 0.5).
    pub fn partner_share(&self) -> f32 {
        self.partner_weight.unwrap_or(0.5)
    }

    /// The fused reading's gain (`partner_gain`, else 1).
    pub fn partner_gain(&self) -> f32 {
        self.partner_gain.unwrap_or(1.0)
    }

    /// The same config naming no partner: for a network written from this one that does not
    /// take the partner along.
    pub fn without_partner(self) -> Self {
        Self { partner: None, partner_weight: None, partner_gain: None, ..self }
    }

    /// Whether inference averages each window with its mirror image (`flip_average`).
    pub fn flips(&self) -> bool {
        self.flip_average.unwrap_or(false)
    }

    /// The views inference classifies besides the window itself, in this order: its mirror
    /// (`flip_average`), then the window zoomed by `zoom_view` and that one's mirror. Each is of
    /// the window ending a frame earlier, as the stream has them (its worker runs them off the
    /// calling thread while the loop waits for the next frame).
    pub fn extra_views(&self) -> Vec<ExtraView> {
        let mut views = Vec::new();
        if self.flips() {
            views.push(ExtraView { mirror: true, zoom: 1.0 });
        }
        if let Some(zoom) = self.zoom_view.filter(|z| *z != 1.0) {
            views.push(ExtraView { mirror: false, zoom });
            if self.flips() {
                views.push(ExtraView { mirror: true, zoom });
            }
        }
        views
    }

    /// The bias added to each class's logit after the views' mean: `neutral_bias` on `neutral`
    /// (when the classes have it), 0 elsewhere; empty when there is none.
    pub fn logit_bias(&self) -> Vec<f32> {
        let names = self.classes();
        match (self.neutral_bias.filter(|b| *b != 0.0), names.iter().position(|c| c == "neutral")) {
            (Some(b), Some(n)) => (0..names.len()).map(|i| if i == n { b } else { 0.0 }).collect(),
            _ => Vec::new(),
        }
    }

    /// How inference reads a window: its extra views, how a mirror's classes read back, the bias.
    pub fn readout(&self) -> Readout {
        Readout { views: self.extra_views(), mirror: self.mirrored_classes(), bias: self.logit_bias() }
    }

    /// For each class (logit order), the class its mirror image is: `blink_left` ⇄
    /// `blink_right`, every other class itself.
    pub fn mirrored_classes(&self) -> Vec<usize> {
        let names = self.classes();
        (0..names.len()).map(|i| facepilot_gestures::mirrored(&names, i).unwrap_or(i)).collect()
    }

    /// Checks the values a network can be built from, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.width.is_finite() && self.width > 0.0 && self.width <= 4.0) {
            return Err(format!("width {} must be in (0, 4]", self.width));
        }
        for (name, v) in [
            ("num_classes", self.num_classes),
            ("proj_dim", self.proj_dim),
            ("hidden", self.hidden),
            ("attn_dim", self.attn_dim),
            ("frames", self.frames),
            ("frame_stride", self.frame_stride),
        ] {
            if v == 0 {
                return Err(format!("{name} must be at least 1"));
            }
        }
        if let Some(z) = self.zoom_view {
            check_zoom_view(z).map_err(|e| format!("zoom_view {e}"))?;
        }
        if let Some(b) = self.neutral_bias {
            check_neutral_bias(b).map_err(|e| format!("neutral_bias {e}"))?;
        }
        if let Some(i) = self.input.as_deref().filter(|i| *i != INPUT_LUMA_MESH) {
            return Err(format!("input {i:?} is not known (absent for RGB, or \"{INPUT_LUMA_MESH}\")"));
        }
        if self.soften_luma.is_some() && !self.luma_mesh() {
            return Err(format!("soften_luma is for an \"input\": \"{INPUT_LUMA_MESH}\" model only"));
        }
        if self.soften_luma.is_some_and(|r| r == 0 || r > 16) {
            return Err(format!("soften_luma {:?} must be a blur radius of 1–16 px", self.soften_luma));
        }
        if self.partner.as_deref().is_some_and(|p| p.trim().is_empty()) {
            return Err("partner must name a model folder".into());
        }
        if self.partner_weight.is_some_and(|w| !(w > 0.0 && w < 1.0)) {
            return Err(format!("partner_weight {:?} must be in (0, 1)", self.partner_weight));
        }
        if self.partner_gain.is_some_and(|g| !(g > 0.0 && g.is_finite())) {
            return Err(format!("partner_gain {:?} must be a positive number", self.partner_gain));
        }
        if let Some([low, high]) = self.exposure
            && !(low > 0.0 && low <= high && high <= 1.0)
        {
            return Err(format!("exposure {:?} must be a range [low, high] within (0, 1]", self.exposure));
        }
        if self.image_size < 32 {
            return Err(format!("image_size {} must be at least 32 (GhostNet's stride)", self.image_size));
        }
        if !self.class_names.is_empty() && self.class_names.len() != self.num_classes {
            return Err(format!("{} class names for {} classes", self.class_names.len(), self.num_classes));
        }
        Ok(())
    }
}

/// A `zoom_view` factor: finite, in [0.5, 2].
pub fn check_zoom_view(z: f32) -> Result<f32, String> {
    (z.is_finite() && (0.5..=2.0).contains(&z)).then_some(z).ok_or_else(|| format!("{z} must be in [0.5, 2]"))
}

/// A `neutral_bias`: finite, within ±10.
pub fn check_neutral_bias(b: f32) -> Result<f32, String> {
    (b.is_finite() && b.abs() <= 10.0).then_some(b).ok_or_else(|| format!("{b} must be finite and within ±10"))
}

/// timm's `make_divisible`: round `v` to a multiple of `divisor`, never below 90% of `v`.
pub fn make_divisible(v: f64, divisor: usize) -> usize {
    let d = divisor as f64;
    let mut new_v = (((v + d / 2.0) as usize) / divisor * divisor).max(divisor);
    if (new_v as f64) < 0.9 * v {
        new_v += divisor;
    }
    new_v
}

/// One GhostNet bottleneck row of timm's table: kernel, expansion, output, SE ratio, stride.
#[derive(Debug, Clone, Copy)]
pub struct BlockSpec {
    /// Depthwise kernel size of the stride-2 conv and the shortcut.
    pub kernel: usize,
    /// Expanded (middle) channels at width 1.0.
    pub expansion: usize,
    /// Output channels at width 1.0.
    pub out: usize,
    /// Squeeze-excite reduction ratio; 0 means no SE.
    pub se_ratio: f64,
    /// Stride of the block (1 or 2).
    pub stride: usize,
}

const fn b(kernel: usize, expansion: usize, out: usize, se_ratio: f64, stride: usize) -> BlockSpec {
    BlockSpec { kernel, expansion, out, se_ratio, stride }
}

/// GhostNet v1's stages (timm `ghostnet.py` `cfgs`), `blocks.0` … `blocks.8`.
pub const GHOSTNET_STAGES: [&[BlockSpec]; 9] = [
    &[b(3, 16, 16, 0.0, 1)],
    &[b(3, 48, 24, 0.0, 2)],
    &[b(3, 72, 24, 0.0, 1)],
    &[b(5, 72, 40, 0.25, 2)],
    &[b(5, 120, 40, 0.25, 1)],
    &[b(3, 240, 80, 0.0, 2)],
    &[
        b(3, 200, 80, 0.0, 1),
        b(3, 184, 80, 0.0, 1),
        b(3, 184, 80, 0.0, 1),
        b(3, 480, 112, 0.25, 1),
        b(3, 672, 112, 0.25, 1),
    ],
    &[b(5, 672, 160, 0.25, 2)],
    &[b(5, 960, 160, 0.0, 1), b(5, 960, 160, 0.25, 1), b(5, 960, 160, 0.0, 1), b(5, 960, 160, 0.25, 1)],
];

/// Stem channels at a width.
pub fn stem_channels(width: f64) -> usize {
    make_divisible(16.0 * width, 4)
}

/// Channels of the final 1×1 ConvBnAct (`blocks.9`), the feature-map depth.
pub fn feature_channels(width: f64) -> usize {
    make_divisible(960.0 * width, 4)
}

/// The width whose stem has `stem` channels, among timm's supported widths.
pub fn width_from_stem(stem: usize) -> Option<f64> {
    [0.5, 1.0, 1.3, 0.75, 1.5, 2.0].into_iter().find(|&w| stem_channels(w) == stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn make_divisible_matches_timm() {
        assert_eq!(make_divisible(18.0, 4), 20);
        assert_eq!(make_divisible(30.0, 4), 32);
        assert_eq!(make_divisible(120.0, 4), 120);
        assert_eq!(stem_channels(1.3), 20);
        assert_eq!(stem_channels(0.5), 8);
        assert_eq!(feature_channels(1.0), 960);
    }

    #[test]
    fn a_mirror_swaps_the_blinks_by_name_and_old_configs_leave_it_off() {
        let c = GbaConfig::new();
        let m = c.mirrored_classes();
        let id = |n: &str| c.classes().iter().position(|k| k == n).unwrap();
        assert_eq!(m[id("blink_left")], id("blink_right"));
        assert_eq!(m[id("blink_right")], id("blink_left"));
        assert_eq!(m.iter().enumerate().filter(|(i, j)| i != *j).count(), 2);
        let mut ten = GbaConfig::new().with_num_classes(3);
        ten.class_names = vec!["neutral".into(), "blink_right".into(), "smile".into()];
        assert_eq!(ten.mirrored_classes(), vec![0, 1, 2], "a lone blink has no partner to swap with");
        // A config.json from before the field: every other key, that one absent.
        let mut old = serde_json::to_value(GbaConfig::new()).unwrap();
        old.as_object_mut().unwrap().remove("flip_average");
        let old: GbaConfig = serde_json::from_value(old).unwrap();
        assert!(!old.flips());
        let on = GbaConfig::new().with_flip_average(Some(true));
        let back: GbaConfig = serde_json::from_str(&serde_json::to_string(&on).unwrap()).unwrap();
        assert!(back.flips());
    }

    #[test]
    fn the_extra_views_follow_the_switches_and_a_bad_zoom_is_named() {
        let v = |mirror, zoom| ExtraView { mirror, zoom };
        assert!(GbaConfig::new().extra_views().is_empty());
        let flip = GbaConfig::new().with_flip_average(Some(true));
        assert_eq!(flip.extra_views(), vec![v(true, 1.0)]);
        let both = flip.clone().with_zoom_view(Some(1.04));
        assert_eq!(both.extra_views(), vec![v(true, 1.0), v(false, 1.04), v(true, 1.04)]);
        assert_eq!(GbaConfig::new().with_zoom_view(Some(1.04)).extra_views(), vec![v(false, 1.04)]);
        assert_eq!(flip.clone().with_zoom_view(Some(1.0)).extra_views(), vec![v(true, 1.0)], "1 is no zoom");
        for bad in [f32::NAN, 3.0, 0.0] {
            let e = GbaConfig::new().with_zoom_view(Some(bad)).validate().unwrap_err();
            assert!(e.contains("zoom_view"), "{e}");
        }
        let back: GbaConfig = serde_json::from_str(&serde_json::to_string(&both).unwrap()).unwrap();
        assert_eq!(back.extra_views(), both.extra_views());
    }

    #[test]
    fn the_neutral_bias_lands_on_neutral_alone() {
        assert!(GbaConfig::new().logit_bias().is_empty());
        let c = GbaConfig::new().with_neutral_bias(Some(0.5));
        let b = c.logit_bias();
        assert_eq!(b.len(), 11);
        assert_eq!(b[c.classes().iter().position(|n| n == "neutral").unwrap()], 0.5);
        assert_eq!(b.iter().sum::<f32>(), 0.5);
        let mut ten = GbaConfig::new().with_num_classes(2).with_neutral_bias(Some(0.5));
        ten.class_names = vec!["smile".into(), "frown".into()];
        assert!(ten.logit_bias().is_empty(), "no neutral class, no bias");
        for bad in [f32::INFINITY, f32::NAN, 11.0] {
            let e = GbaConfig::new().with_neutral_bias(Some(bad)).validate().unwrap_err();
            assert!(e.contains("neutral_bias"), "{e}");
        }
    }

    #[test]
    fn an_exposure_range_is_checked_and_read_back() {
        let c = GbaConfig::new().with_exposure(Some([0.7, 0.85]));
        assert!(c.validate().is_ok());
        let back: GbaConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back.exposure, Some([0.7, 0.85]));
        let mut old = serde_json::to_value(GbaConfig::new()).unwrap();
        old.as_object_mut().unwrap().remove("exposure");
        let absent: GbaConfig = serde_json::from_value(old).unwrap();
        assert_eq!(absent.exposure, None, "configs written before it");
        for bad in [[0.0, 0.5], [0.9, 0.8], [0.5, 1.5], [f32::NAN, 0.8], [0.5, f32::INFINITY]] {
            let e = GbaConfig::new().with_exposure(Some(bad)).validate().unwrap_err();
            assert!(e.contains("exposure"), "{e}");
        }
    }

    #[test]
    fn width_is_recovered_from_the_stem() {
        for w in [0.5, 1.0, 1.3] {
            assert_eq!(width_from_stem(stem_channels(w)), Some(w));
        }
    }
}
