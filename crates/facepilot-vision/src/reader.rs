//! What reads the face crops: the model's network fed the input its config asks for (the crop's
//! RGB, or the face mesh's lines over its luminance, [`crate::mesh_input`]), and, for a model
//! with a partner ([`GbaConfig::partner`]), the partner on the same crops on a thread of its
//! own, the two readings fused ([`fuse_rows`]). A network whose config has an `exposure` range
//! ([`GbaConfig::exposure`]) reads each crop brightened or darkened into it; the other network
//! reads the crop as it came, unless its own config says so too.

use std::sync::mpsc::{Receiver, Sender, channel};

use facepilot_model::folder::Partner;
use facepilot_model::infer::{fuse_rows, softmax_row};
use facepilot_model::{Gba, GbaConfig};

use crate::mesh_input::MeshInput;
use crate::stream::StreamingRecognizer;

/// One network over a stream of crops.
struct Network {
    recognizer: StreamingRecognizer,
    /// For a network that reads the luma-and-mesh input: the face mesh that converts each crop.
    mesh_input: Option<MeshInput>,
    /// The crop as the network reads it, for a config with an `exposure` range.
    exposed: Vec<u8>,
}

impl Network {
    fn new(config: GbaConfig, net: &Gba) -> Result<Self, String> {
        let mesh_input = match (config.luma_mesh(), config.soften_luma) {
            (false, _) => None,
            (true, None) => Some(MeshInput::new()?),
            (true, Some(radius)) => Some(MeshInput::softened(radius)?),
        };
        Ok(Self { recognizer: StreamingRecognizer::new(config, net), mesh_input, exposed: Vec::new() })
    }

    /// Takes a crop of the network's size.
    fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let config = self.recognizer.config();
        let crop = match config.exposure {
            Some(range) => {
                self.exposed.clear();
                self.exposed.extend_from_slice(crop);
                facepilot_gestures::expose(&mut self.exposed, config.image_size, range);
                &self.exposed[..]
            }
            None => crop,
        };
        match &mut self.mesh_input {
            Some(m) => self.recognizer.push(&m.convert(crop, self.recognizer.config().image_size)),
            None => self.recognizer.push(crop),
        }
    }
}

/// What the partner's worker is told.
enum Job {
    /// A crop (the model's size, RGB).
    Crop(Vec<u8>),
    /// Forget the history.
    Reset,
}

/// The partner on a thread of its own, one frame behind: it reads each crop once the loop has
/// sent that frame's commands ([`Reader::flush`]), while the loop waits for the next frame, so
/// that its face mesh and network add nothing to a frame's latency. Each window's reading is
/// fused with the partner's of the window ending a frame earlier, ready by then (as the extra
/// views are, [`crate::stream`]); `eval` scores it the same way.
struct PartnerWorker {
    jobs: Sender<Job>,
    /// Each crop's reading, and the µs the worker spent on it.
    done: Receiver<(Option<Vec<f32>>, u64)>,
    weight: f32,
    /// The fused reading's gain.
    gain: f32,
    /// The last crop pushed, until `flush` hands it over.
    staged: Option<Vec<u8>>,
    /// A crop handed over whose reading has not been taken yet.
    in_flight: bool,
    /// The worker's time on the reading taken last, µs.
    busy_us: u64,
}

impl PartnerWorker {
    fn start(partner: &Partner) -> Result<Self, String> {
        let mut network = Network::new(partner.config.clone(), &partner.net)?;
        let (jobs, inbox) = channel::<Job>();
        let (outbox, done) = channel();
        std::thread::Builder::new()
            .name("partner".into())
            .spawn(move || {
                for job in inbox {
                    let t0 = std::time::Instant::now();
                    let reading = match job {
                        Job::Crop(crop) => network.push(&crop),
                        Job::Reset => {
                            network.recognizer.reset();
                            continue;
                        }
                    };
                    if outbox.send((reading, t0.elapsed().as_micros() as u64)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| format!("starting the partner's thread: {e}"))?;
        Ok(Self { jobs, done, weight: partner.weight, gain: partner.gain, staged: None, in_flight: false, busy_us: 0 })
    }

    /// Hands the staged crop to the worker.
    fn flush(&mut self) {
        if let Some(crop) = self.staged.take() {
            // A worker that is gone reads nothing more: the model's readings wait (None).
            self.in_flight = self.jobs.send(Job::Crop(crop)).is_ok();
        }
    }

    /// The reading of the crop handed over last, waiting for it if need be.
    fn take(&mut self) -> Option<Vec<f32>> {
        self.busy_us = 0;
        if !std::mem::take(&mut self.in_flight) {
            return None;
        }
        let (reading, us) = self.done.recv().ok()?;
        self.busy_us = us;
        reading
    }

    fn reset(&mut self) {
        self.staged = None;
        let _ = self.take();
        let _ = self.jobs.send(Job::Reset);
    }
}

/// The model (and its partner, if it has one) over a stream of crops.
pub struct Reader {
    main: Network,
    partner: Option<PartnerWorker>,
}

impl Reader {
    /// The model's network alone.
    pub fn new(config: GbaConfig, net: &Gba) -> Result<Self, String> {
        Ok(Self { main: Network::new(config, net)?, partner: None })
    }

    /// With the partner the model's config names (`facepilot_model::folder::load_partner`).
    pub fn with_partner(mut self, partner: Option<&Partner>) -> Result<Self, String> {
        self.partner = partner.map(PartnerWorker::start).transpose()?;
        Ok(self)
    }

    /// The model's configuration.
    pub fn config(&self) -> &GbaConfig {
        self.main.recognizer.config()
    }

    /// Takes a face crop (`size × size` RGB, the model's size); the class probabilities of the
    /// window ending on it, fused with the partner's of the window ending a frame earlier, once
    /// both are in.
    pub fn push(&mut self, crop: &[u8]) -> Option<Vec<f32>> {
        let Some(partner) = &mut self.partner else { return self.main.push(crop) };
        // A caller that did not flush the last frame: hand it over now, to run beside this one.
        partner.flush();
        let main = self.main.push(crop);
        let other = partner.take();
        partner.staged = Some(crop.to_vec());
        let (p, q) = (main?, other?);
        // Probabilities stand in for logits as their logarithms (floored: an underflowed 0).
        let ln = |v: Vec<f32>| -> Vec<f32> { v.into_iter().map(|x| x.max(1e-30).ln()).collect() };
        let k = p.len();
        Some(softmax_row(&fuse_rows(&ln(p), &ln(q), k, partner.weight, partner.gain)))
    }

    /// Starts the background work on the last frame pushed: the model's extra views (see
    /// [`StreamingRecognizer::flush`]) and the partner's reading. Call it once the frame's
    /// commands are sent; otherwise the next `push` does it.
    pub fn flush(&mut self) {
        self.main.recognizer.flush();
        if let Some(p) = &mut self.partner {
            p.flush();
        }
    }

    /// Forgets the history (after the face was lost).
    pub fn reset(&mut self) {
        self.main.recognizer.reset();
        if let Some(p) = &mut self.partner {
            p.reset();
        }
    }

    /// Time spent off the calling thread on the frame before, µs: the model's extra views
    /// ([`StreamingRecognizer::background_us`]) and the partner's reading.
    pub fn background_us(&self) -> u64 {
        self.main.recognizer.background_us() + self.partner.as_ref().map_or(0, |p| p.busy_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small network with random weights (each call's its own) and its config.
    fn network() -> (GbaConfig, Gba) {
        let config = GbaConfig { width: 0.5, image_size: 32, frames: 2, frame_stride: 2, ..GbaConfig::new() };
        let net = Gba::new(&config, &facepilot_model::infer::cpu()).unwrap();
        (config, net)
    }

    #[test]
    fn with_a_partner_each_window_reads_as_the_two_networks_fused() {
        let ((config, net), (pc, pnet)) = (network(), network());
        let partner = Partner { config: pc.clone(), net: pnet.clone(), weight: 0.4, gain: 1.5 };
        let mut fused = Reader::new(config.clone(), &net).unwrap().with_partner(Some(&partner)).unwrap();
        let (mut alone, mut other) = (StreamingRecognizer::new(config, &net), StreamingRecognizer::new(pc, &pnet));
        let (mut read, mut earlier) = (0, None);
        for i in 0..7u32 {
            let crop: Vec<u8> = (0..32 * 32 * 3u32).map(|j| ((j * 7 + i * 31) % 251) as u8).collect();
            let got = fused.push(&crop);
            if i % 2 == 0 {
                fused.flush(); // as the loop does once a frame's commands are out; else push does it
            }
            // The partner's window ends a frame earlier.
            let (p, q) = (alone.push(&crop), std::mem::replace(&mut earlier, other.push(&crop)));
            assert_eq!(got.is_some(), p.is_some() && q.is_some(), "frame {i}");
            let (Some(got), Some(p), Some(q)) = (got, p, q) else { continue };
            let ln = |v: &[f32]| v.iter().map(|x| x.ln()).collect::<Vec<_>>();
            let want = softmax_row(&fuse_rows(&ln(&p), &ln(&q), p.len(), 0.4, 1.5));
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() < 1e-5, "{got:?} vs {want:?}");
            }
            assert_ne!(p, q, "two networks with other weights read differently");
            read += 1;
        }
        assert_eq!(read, 4, "a window of 2 frames 2 apart spans 3, the partner's a frame later");
        // After a reset both wait for a full window again.
        fused.reset();
        assert!(fused.push(&[0; 32 * 32 * 3]).is_none());
    }

    #[test]
    fn with_an_exposure_range_a_dark_crop_reads_as_the_crop_brightened() {
        let (config, net) = network();
        let exposed = GbaConfig { exposure: Some([0.7, 0.85]), ..config.clone() };
        let (mut reader, mut plain) = (Reader::new(exposed, &net).unwrap(), Reader::new(config.clone(), &net).unwrap());
        let mut alone = StreamingRecognizer::new(config, &net);
        for i in 0..4u32 {
            let dark: Vec<u8> = (0..32 * 32 * 3u32).map(|j| ((j * 7 + i * 31) % 60) as u8).collect();
            let mut bright = dark.clone();
            assert!(facepilot_gestures::expose(&mut bright, 32, [0.7, 0.85]) > 2.0);
            let (got, raw, want) = (reader.push(&dark), plain.push(&dark), alone.push(&bright));
            assert_eq!(got, want, "frame {i}");
            if let (Some(got), Some(raw)) = (got, raw) {
                assert_ne!(got, raw, "the dark crop as it came reads otherwise");
            }
        }
    }
}
