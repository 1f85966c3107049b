//! The streaming recognizer: each frame's features are computed once and kept in a ring as
//! long as the model's window (T frames, `frame_stride` apart — the sampling training used);
//! every new frame classifies the window that ends on it.

use std::collections::VecDeque;

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::preprocess::normalise_into;
use facepilot_model::engine::FrameEngine;
use facepilot_model::infer::{cpu, softmax_row, values};
use facepilot_model::{Gba, GbaConfig};

/// A trained network run frame by frame.
pub struct StreamingRecognizer {
    engine: FrameEngine,
    net: Gba,
    config: GbaConfig,
    ring: VecDeque<Vec<f32>>,
    input: Vec<f32>,
    device: Device,
}

impl StreamingRecognizer {
    /// Prepares `net` (its `config` gives size, window and stride). The per-frame path runs on
    /// the calling thread only, leaving the other core to the rest of the loop.
    pub fn new(config: GbaConfig, net: &Gba) -> Self {
        let size = config.image_size;
        Self {
            engine: FrameEngine::new(net),
            net: net.clone().fold(),
            ring: VecDeque::with_capacity(Self::span_of(&config)),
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
    }

    /// Takes a face crop (`size × size` RGB); returns the class probabilities of the window
    /// ending on it, once enough frames are in.
    pub fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let s = self.config.image_size;
        normalise_into(crop, s, &mut self.input);
        let feat = self.engine.frame(&self.input, s);
        if self.ring.len() == self.span() {
            self.ring.pop_front();
        }
        self.ring.push_back(feat);
        if self.ring.len() < self.span() {
            return None;
        }
        let p = self.engine.feature_dim();
        let t = self.config.frames;
        let mut window = Vec::with_capacity(t * p);
        for i in (0..self.ring.len()).step_by(self.config.frame_stride) {
            window.extend_from_slice(&self.ring[i]);
        }
        let x = Tensor::<3>::from_data(TensorData::new(window, [1, t, p]), &self.device);
        Some(softmax_row(&values(self.net.classify(x))))
    }
}
