//! The streaming recognizer: each frame's features are computed once and kept in a ring as
//! long as the model's window (T frames, `frame_stride` apart — the sampling training used);
//! every new frame classifies the window that ends on it. A config with `flip_average` keeps
//! a second ring for the mirrored frames and averages the two windows' logits, as `eval` does.

use std::collections::VecDeque;

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::preprocess::normalise_into;
use facepilot_model::engine::FrameEngine;
use facepilot_model::engine::pool::SpinPool;
use facepilot_model::infer::{average_mirrored, cpu, mirror_planes, softmax_row, values};
use facepilot_model::{Gba, GbaConfig};

/// A trained network run frame by frame.
pub struct StreamingRecognizer {
    engine: FrameEngine,
    net: Gba,
    config: GbaConfig,
    ring: VecDeque<Vec<f32>>,
    /// The mirrored frames' features and the class map back, when the config averages them.
    mirrored: Option<(VecDeque<Vec<f32>>, Vec<usize>)>,
    /// The thread the mirror view runs on (none without `flip_average`).
    helper: SpinPool,
    input: Vec<f32>,
    device: Device,
}

impl StreamingRecognizer {
    /// Prepares `net` (its `config` gives size, window and stride). The per-frame path runs on
    /// the calling thread only, leaving the other core to the rest of the loop; with
    /// `flip_average`, the mirror view's features run beside it on a helper thread.
    pub fn new(config: GbaConfig, net: &Gba) -> Self {
        let size = config.image_size;
        Self {
            engine: FrameEngine::new(net),
            net: net.clone().fold(),
            ring: VecDeque::with_capacity(Self::span_of(&config)),
            mirrored: config
                .flips()
                .then(|| (VecDeque::with_capacity(Self::span_of(&config)), config.mirrored_classes())),
            helper: SpinPool::new(usize::from(config.flips())),
            input: vec![0.0; 3 * size * size],
            config,
            device: cpu(),
        }
    }

    fn span_of(c: &GbaConfig) -> usize {
        (c.frames - 1) * c.frame_stride + 1
    }

    /// The model's configuration.
    pub fn config(&self) -> &GbaConfig {
        &self.config
    }

    /// Frames of history a window needs.
    pub fn span(&self) -> usize {
        Self::span_of(&self.config)
    }

    /// Forgets the history (after the face was lost).
    pub fn reset(&mut self) {
        self.ring.clear();
        if let Some((ring, _)) = &mut self.mirrored {
            ring.clear();
        }
    }

    /// Takes a face crop (`size × size` RGB); returns the class probabilities of the window
    /// ending on it, once enough frames are in.
    pub fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let s = self.config.image_size;
        let span = self.span();
        normalise_into(crop, s, &mut self.input);
        match &mut self.mirrored {
            None => push_ring(&mut self.ring, self.engine.frame(&self.input, s), span),
            Some((ring, _)) => {
                // The mirror view on a helper thread, so that it adds little to the frame's
                // latency (the features are computed on the calling thread alone otherwise).
                let mut mirrored = self.input.clone();
                mirror_planes(&mut mirrored, s);
                let (plain, flipped) = self.engine.frame_pair(&self.input, &mirrored, s, &self.helper);
                push_ring(&mut self.ring, plain, span);
                push_ring(ring, flipped, span);
            }
        }
        if self.ring.len() < span {
            return None;
        }
        let (p, t, stride) = (self.engine.feature_dim(), self.config.frames, self.config.frame_stride);
        let mut windows = Vec::with_capacity(2 * t * p);
        let rings = std::iter::once(&self.ring).chain(self.mirrored.as_ref().map(|(r, _)| r));
        for ring in rings.clone() {
            for i in (0..span).step_by(stride) {
                windows.extend_from_slice(&ring[i]);
            }
        }
        let views = rings.count();
        let x = Tensor::<3>::from_data(TensorData::new(windows, [views, t, p]), &self.device);
        let mut logits = values(self.net.classify(x));
        if let Some((_, mirror)) = &self.mirrored {
            let (plain, flipped) = logits.split_at_mut(mirror.len());
            average_mirrored(plain, flipped, mirror);
            logits.truncate(mirror.len());
        }
        Some(softmax_row(&logits))
    }
}

/// Appends a frame's features, dropping the oldest beyond `span`.
fn push_ring(ring: &mut VecDeque<Vec<f32>>, feat: Vec<f32>, span: usize) {
    if ring.len() == span {
        ring.pop_front();
    }
    ring.push_back(feat);
}
