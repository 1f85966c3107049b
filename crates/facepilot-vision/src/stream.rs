//! The streaming recognizer: each frame's features are computed once and kept in a ring as
//! long as the model's window (T frames, `frame_stride` apart — the sampling training used);
//! every new frame classifies the window that ends on it.
//!
//! A config with `flip_average` also runs the mirror view: a worker thread takes each frame's
//! mirrored input once the loop has sent the frame's commands ([`StreamingRecognizer::flush`]),
//! computes its features into a ring of its own while the loop waits for the next frame, and
//! classifies the mirrored window ending there. Each window's logits are averaged with those of
//! the mirrored window ending one frame earlier, ready by then, so the mirror view adds little to
//! a frame's latency. `eval` scores it the same way.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

use burn::prelude::*;
use burn::tensor::TensorData;
use facepilot_data::preprocess::normalise_into;
use facepilot_model::engine::FrameEngine;
use facepilot_model::infer::{average_mirrored, cpu, mirror_planes, softmax_row, values};
use facepilot_model::{Gba, GbaConfig};

/// A trained network run frame by frame.
pub struct StreamingRecognizer {
    view: View,
    config: GbaConfig,
    mirror: Option<Mirror>,
    input: Vec<f32>,
}

/// One view's frame features and window classifier.
struct View {
    engine: Arc<FrameEngine>,
    net: Gba,
    ring: VecDeque<Vec<f32>>,
    size: usize,
    frames: usize,
    stride: usize,
    span: usize,
    device: Device,
}

impl View {
    fn new(engine: Arc<FrameEngine>, net: Gba, config: &GbaConfig) -> Self {
        let span = config.window_span();
        Self {
            engine,
            net,
            ring: VecDeque::with_capacity(span),
            size: config.image_size,
            frames: config.frames,
            stride: config.frame_stride,
            span,
            device: cpu(),
        }
    }

    /// Adds a normalised frame; the logits of the window ending on it, once the ring is full.
    fn push(&mut self, input: &[f32]) -> Option<Vec<f32>> {
        if self.ring.len() == self.span {
            self.ring.pop_front();
        }
        self.ring.push_back(self.engine.frame(input, self.size));
        if self.ring.len() < self.span {
            return None;
        }
        let p = self.engine.feature_dim();
        let mut window = Vec::with_capacity(self.frames * p);
        for i in (0..self.span).step_by(self.stride) {
            window.extend_from_slice(&self.ring[i]);
        }
        let x = Tensor::<3>::from_data(TensorData::new(window, [1, self.frames, p]), &self.device);
        Some(values(self.net.classify(x)))
    }
}

/// What the mirror view's worker is told.
enum Job {
    /// A mirrored, normalised frame.
    Frame(Vec<f32>),
    /// Forget the history.
    Reset,
}

impl Job {
    /// The frame it carries, if any (what a failed send hands back).
    fn into_frame(self) -> Option<Vec<f32>> {
        match self {
            Job::Frame(x) => Some(x),
            Job::Reset => None,
        }
    }
}

/// What the worker hands back for a frame: the mirrored window's logits (once its ring is
/// full) and the microseconds it worked on it.
type Done = (Option<Vec<f32>>, u64);

/// The worker's two ends: frames in, what each gave out.
type Worker = (Sender<Job>, Receiver<Done>);

/// The mirror view, on a worker thread one frame behind (or here, if none could start).
struct Mirror {
    /// For each class, the class its mirror image is.
    classes: Vec<usize>,
    worker: Option<Worker>,
    /// Without a worker: the view itself, run on the calling thread.
    inline: View,
    in_flight: bool,
    /// This frame's mirrored input, until `flush` hands it over.
    staged: Option<Vec<f32>>,
    /// The mirrored window's logits ready for the next frame.
    ready: Option<Vec<f32>>,
    /// Time the view's work that ended during this `push` took, µs.
    busy_us: u64,
}

impl Mirror {
    fn new(engine: Arc<FrameEngine>, net: &Gba, config: &GbaConfig) -> Self {
        let (jobs, inbox) = channel::<Job>();
        let (outbox, done) = channel();
        let mut view = View::new(engine.clone(), net.clone(), config);
        let spawned = std::thread::Builder::new().name("mirror-view".into()).spawn(move || {
            for job in inbox {
                match job {
                    Job::Frame(x) => {
                        let t0 = std::time::Instant::now();
                        let logits = view.push(&x);
                        if outbox.send((logits, t0.elapsed().as_micros() as u64)).is_err() {
                            break;
                        }
                    }
                    Job::Reset => view.ring.clear(),
                }
            }
        });
        Self {
            classes: config.mirrored_classes(),
            worker: spawned.is_ok().then_some((jobs, done)),
            inline: View::new(engine, net.clone(), config),
            in_flight: false,
            staged: None,
            ready: None,
            busy_us: 0,
        }
    }

    /// The logits of the mirrored window ending on the previous frame.
    fn take(&mut self) -> Option<Vec<f32>> {
        if self.in_flight {
            self.in_flight = false;
            match self.worker.as_ref().map(|(_, done)| done.recv()) {
                Some(Ok((logits, us))) => {
                    self.ready = logits;
                    self.busy_us += us;
                }
                _ => self.worker = None, // it stopped: the view runs here from now on
            }
        }
        self.ready.take()
    }

    /// Keeps this frame's mirrored input for `flush`.
    fn stage(&mut self, input: &[f32], s: usize) {
        let mut mirrored = input.to_vec();
        mirror_planes(&mut mirrored, s);
        self.staged = Some(mirrored);
    }

    /// Hands the staged input to the worker. Waking it can cost the calling thread its core for
    /// a millisecond or two, which is why this waits until the frame's commands are out.
    fn flush(&mut self) {
        let Some(mirrored) = self.staged.take() else { return };
        let unsent = match &self.worker {
            Some((jobs, _)) => jobs.send(Job::Frame(mirrored)).err().and_then(|e| e.0.into_frame()),
            None => Some(mirrored),
        };
        self.in_flight = unsent.is_none();
        if let Some(mirrored) = unsent {
            self.worker = None;
            let t0 = std::time::Instant::now();
            self.ready = self.inline.push(&mirrored);
            self.busy_us += t0.elapsed().as_micros() as u64;
        }
    }

    fn reset(&mut self) {
        self.staged = None;
        let _ = self.take();
        if let Some((jobs, _)) = &self.worker {
            let _ = jobs.send(Job::Reset);
        }
        self.inline.ring.clear();
    }
}

impl StreamingRecognizer {
    /// Prepares `net` (its `config` gives size, window and stride). The per-frame path runs on
    /// the calling thread only, leaving the other core to the rest of the loop (and, with
    /// `flip_average`, to the mirror view's worker).
    pub fn new(config: GbaConfig, net: &Gba) -> Self {
        let size = config.image_size;
        let engine = Arc::new(FrameEngine::new(net));
        let folded = net.clone().fold();
        let mirror = config.flips().then(|| Mirror::new(engine.clone(), &folded, &config));
        Self { view: View::new(engine, folded, &config), mirror, input: vec![0.0; 3 * size * size], config }
    }

    /// The model's configuration.
    pub fn config(&self) -> &GbaConfig {
        &self.config
    }

    /// Frames of history a window needs (`flip_average` waits one more: the mirrored window
    /// ends a frame earlier).
    pub fn span(&self) -> usize {
        self.config.window_span()
    }

    /// Forgets the history (after the face was lost).
    pub fn reset(&mut self) {
        self.view.ring.clear();
        if let Some(m) = &mut self.mirror {
            m.reset();
        }
    }

    /// Time the mirror view's work that ended during the last `push` took (on the frame before,
    /// off the calling thread), µs; 0 without `flip_average`: for the recognizer's share of the CPU.
    pub fn background_us(&self) -> u64 {
        self.mirror.as_ref().map_or(0, |m| m.busy_us)
    }

    /// Starts the mirror view's work on the last frame pushed (with `flip_average`; otherwise
    /// nothing): call it once the frame's commands are sent. Without it the next `push` does it.
    pub fn flush(&mut self) {
        if let Some(m) = &mut self.mirror {
            m.flush();
        }
    }

    /// Takes a face crop (`size × size` RGB); returns the class probabilities of the window
    /// ending on it, once enough frames are in.
    pub fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let s = self.config.image_size;
        normalise_into(crop, s, &mut self.input);
        if let Some(m) = &mut self.mirror {
            m.busy_us = 0;
            // A caller that did not flush the last frame: hand it over now, to run beside this one.
            m.flush();
        }
        let plain = self.view.push(&self.input);
        let Some(m) = &mut self.mirror else {
            return plain.map(|l| softmax_row(&l));
        };
        let mirrored = m.take();
        m.stage(&self.input, s);
        let (mut logits, mirrored) = (plain?, mirrored?);
        average_mirrored(&mut logits, &mirrored, &m.classes);
        Some(softmax_row(&logits))
    }
}
