//! The streaming recognizer: each frame's features are computed once and kept in a ring as
//! long as the model's window (T frames, `frame_stride` apart — the sampling training used);
//! every new frame classifies the window that ends on it.
//!
//! A config with extra views (`flip_average`: the mirror image; `zoom_view`: the frame zoomed,
//! and its mirror) runs them on a worker thread: it takes each frame's input once the loop has
//! sent the frame's commands ([`StreamingRecognizer::flush`]), computes each view's features
//! into a ring of its own while the loop waits for the next frame, and classifies each view's
//! window ending there. Each window's logits are averaged with those of the views' windows
//! ending one frame earlier, ready by then, so the views add little to a frame's latency.
//! `eval` scores it the same way.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

use facepilot_gestures::normalise_into;
use facepilot_model::engine::FrameEngine;
use facepilot_model::engine::head::ClipHead;
use facepilot_model::infer::{Readout, softmax_row};
use facepilot_model::{Gba, GbaConfig};

/// A trained network run frame by frame.
pub struct StreamingRecognizer {
    view: View,
    config: GbaConfig,
    extra: Option<Extra>,
    readout: Readout,
    input: Vec<f32>,
}

/// One view's frame features and window classifier.
struct View {
    engine: Arc<FrameEngine>,
    head: Arc<ClipHead>,
    ring: VecDeque<Vec<f32>>,
    size: usize,
    frames: usize,
    stride: usize,
    span: usize,
}

impl View {
    fn new(engine: Arc<FrameEngine>, head: Arc<ClipHead>, config: &GbaConfig) -> Self {
        let span = config.window_span();
        Self {
            engine,
            head,
            ring: VecDeque::with_capacity(span),
            size: config.image_size,
            frames: config.frames,
            stride: config.frame_stride,
            span,
        }
    }

    /// Adds a normalised frame; the logits of the window ending on it, once the ring is full.
    fn push(&mut self, input: &[f32]) -> Option<Vec<f32>> {
        let features = self.engine.frame(input, self.size);
        self.push_features(features)
    }

    /// [`View::push`] with the frame's features already computed.
    fn push_features(&mut self, features: Vec<f32>) -> Option<Vec<f32>> {
        if self.ring.len() == self.span {
            self.ring.pop_front();
        }
        self.ring.push_back(features);
        if self.ring.len() < self.span {
            return None;
        }
        let p = self.engine.feature_dim();
        let mut window = Vec::with_capacity(self.frames * p);
        for i in (0..self.span).step_by(self.stride) {
            window.extend_from_slice(&self.ring[i]);
        }
        Some(self.head.classify(&window))
    }
}

/// What the extra views' worker is told.
enum Job {
    /// A normalised frame.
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

/// What the worker hands back for a frame: the views' windows' logits summed, in class order
/// (once their rings are full), and the microseconds it worked on it.
type Done = (Option<Vec<f32>>, u64);

/// The worker's two ends: frames in, what each gave out.
type Worker = (Sender<Job>, Receiver<Done>);

/// The extra views of a frame (the readout's), each with its own ring of features.
struct Views {
    readout: Readout,
    /// One per `readout.views`, in order.
    rings: Vec<View>,
    /// The views' inputs, reused.
    scratch: Vec<Vec<f32>>,
}

impl Views {
    /// Adds a frame to every view; their windows' logits summed in class order, once full. The
    /// views' features are computed in step, reading the network's larger weights once for all.
    fn push(&mut self, input: &[f32]) -> Option<Vec<f32>> {
        let (Some(first), n) = (self.rings.first(), self.readout.views.len()) else { return None };
        let (engine, size) = (first.engine.clone(), first.size);
        self.scratch.resize_with(n, Vec::new);
        for (spec, x) in self.readout.views.iter().zip(&mut self.scratch) {
            x.clear();
            x.extend_from_slice(input);
            spec.apply(x, size);
        }
        let inputs: Vec<&[f32]> = self.scratch.iter().map(Vec::as_slice).collect();
        let features = engine.frames_in_step(&inputs, size);
        let mut sum: Option<Vec<f32>> = None;
        for ((spec, view), f) in self.readout.views.iter().zip(&mut self.rings).zip(features) {
            if let Some(logits) = view.push_features(f) {
                let acc = sum.get_or_insert_with(|| vec![0.0; logits.len()]);
                self.readout.add(acc, spec, &logits);
            }
        }
        sum
    }

    fn clear(&mut self) {
        self.rings.iter_mut().for_each(|v| v.ring.clear());
    }
}

/// The extra views, on a worker thread one frame behind (or here, if none could start).
struct Extra {
    worker: Option<Worker>,
    /// Without a worker: the views themselves, run on the calling thread.
    inline: Views,
    in_flight: bool,
    /// This frame's input, until `flush` hands it over.
    staged: Option<Vec<f32>>,
    /// The views' summed logits ready for the next frame.
    ready: Option<Vec<f32>>,
    /// Time the views' work that ended during this `push` took, µs.
    busy_us: u64,
}

impl Extra {
    fn new(engine: Arc<FrameEngine>, head: Arc<ClipHead>, config: &GbaConfig, readout: &Readout) -> Self {
        let views = || Views {
            readout: readout.clone(),
            rings: readout.views.iter().map(|_| View::new(engine.clone(), head.clone(), config)).collect(),
            scratch: Vec::new(),
        };
        let (jobs, inbox) = channel::<Job>();
        let (outbox, done) = channel();
        let mut worker_views = views();
        let spawned = std::thread::Builder::new().name("extra-views".into()).spawn(move || {
            for job in inbox {
                match job {
                    Job::Frame(x) => {
                        let t0 = std::time::Instant::now();
                        let logits = worker_views.push(&x);
                        if outbox.send((logits, t0.elapsed().as_micros() as u64)).is_err() {
                            break;
                        }
                    }
                    Job::Reset => worker_views.clear(),
                }
            }
        });
        Self {
            worker: spawned.is_ok().then_some((jobs, done)),
            inline: views(),
            in_flight: false,
            staged: None,
            ready: None,
            busy_us: 0,
        }
    }

    /// The views' summed logits of the windows ending on the previous frame.
    fn take(&mut self) -> Option<Vec<f32>> {
        if self.in_flight {
            self.in_flight = false;
            match self.worker.as_ref().map(|(_, done)| done.recv()) {
                Some(Ok((logits, us))) => {
                    self.ready = logits;
                    self.busy_us += us;
                }
                _ => self.worker = None, // it stopped: the views run here from now on
            }
        }
        self.ready.take()
    }

    /// Hands the staged input to the worker. Waking it can cost the calling thread its core for
    /// a millisecond or two, which is why this waits until the frame's commands are out.
    fn flush(&mut self) {
        let Some(input) = self.staged.take() else { return };
        let unsent = match &self.worker {
            Some((jobs, _)) => jobs.send(Job::Frame(input)).err().and_then(|e| e.0.into_frame()),
            None => Some(input),
        };
        self.in_flight = unsent.is_none();
        if let Some(input) = unsent {
            self.worker = None;
            let t0 = std::time::Instant::now();
            self.ready = self.inline.push(&input);
            self.busy_us += t0.elapsed().as_micros() as u64;
        }
    }

    fn reset(&mut self) {
        self.staged = None;
        let _ = self.take();
        if let Some((jobs, _)) = &self.worker {
            let _ = jobs.send(Job::Reset);
        }
        self.inline.clear();
    }
}

impl StreamingRecognizer {
    /// Prepares `net` (its `config` gives size, window and stride). The per-frame path runs on
    /// the calling thread only, leaving the other core to the rest of the loop (and, with extra
    /// views, to their worker).
    pub fn new(config: GbaConfig, net: &Gba) -> Self {
        let size = config.image_size;
        let engine = Arc::new(FrameEngine::new(net));
        let head = Arc::new(ClipHead::new(net));
        let readout = config.readout();
        let extra = (!readout.views.is_empty()).then(|| Extra::new(engine.clone(), head.clone(), &config, &readout));
        let input = vec![0.0; 3 * size * size];
        Self { view: View::new(engine, head, &config), extra, readout, input, config }
    }

    /// The model's configuration.
    pub fn config(&self) -> &GbaConfig {
        &self.config
    }

    /// Frames of history a window needs (extra views wait one more: their windows end a frame
    /// earlier).
    pub fn span(&self) -> usize {
        self.config.window_span()
    }

    /// Forgets the history (after the face was lost).
    pub fn reset(&mut self) {
        self.view.ring.clear();
        if let Some(e) = &mut self.extra {
            e.reset();
        }
    }

    /// Time the extra views' work that ended during the last `push` took (on the frame before,
    /// off the calling thread), µs; 0 without extra views: for the recognizer's share of the CPU.
    pub fn background_us(&self) -> u64 {
        self.extra.as_ref().map_or(0, |e| e.busy_us)
    }

    /// Starts the extra views' work on the last frame pushed (with `flip_average` or
    /// `zoom_view`; otherwise nothing): call it once the frame's commands are sent. Without it
    /// the next `push` does it.
    pub fn flush(&mut self) {
        if let Some(e) = &mut self.extra {
            e.flush();
        }
    }

    /// Takes a face crop (`size × size` RGB); returns the class probabilities of the window
    /// ending on it, once enough frames are in.
    pub fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let s = self.config.image_size;
        normalise_into(crop, s, &mut self.input);
        if let Some(e) = &mut self.extra {
            e.busy_us = 0;
            // A caller that did not flush the last frame: hand it over now, to run beside this one.
            e.flush();
        }
        let plain = self.view.push(&self.input);
        let mut logits = match &mut self.extra {
            None => plain?,
            Some(e) => {
                let extra = e.take();
                e.staged = Some(self.input.clone());
                let (mut logits, extra) = (plain?, extra?);
                logits.iter_mut().zip(&extra).for_each(|(l, x)| *l += x);
                logits
            }
        };
        self.readout.finish(&mut logits);
        Some(softmax_row(&logits))
    }
}
