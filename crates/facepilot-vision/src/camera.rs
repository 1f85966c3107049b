//! `camera[:N]`: a real camera through nokhwa (feature `camera`). The camera lives on its own
//! capture thread (camera handles need not be `Send`), handing frames over a two-slot channel
//! so a slow consumer sees the newest frames rather than a growing backlog.

use crate::source::{FrameSource, SourceError};

#[cfg(feature = "camera")]
mod real {
    use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

    use facepilot_protocol::time::now_us;
    use nokhwa::Camera;
    use nokhwa::pixel_format::RgbFormat;
    use nokhwa::utils::{CameraIndex, RequestedFormat, RequestedFormatType};

    use crate::source::{Frame, FrameSource, SourceError};

    pub struct CameraSource {
        index: u32,
        frames: Receiver<Result<Frame, String>>,
        fps: f32,
    }

    fn capture(index: u32, tx: SyncSender<Result<Frame, String>>, ready: SyncSender<Result<f32, String>>) {
        let format = RequestedFormat::new::<RgbFormat>(RequestedFormatType::AbsoluteHighestFrameRate);
        let mut cam = match Camera::new(CameraIndex::Index(index), format).and_then(|mut c| c.open_stream().map(|_| c))
        {
            Ok(c) => c,
            Err(e) => {
                let _ = ready.send(Err(e.to_string()));
                return;
            }
        };
        let _ = ready.send(Ok(cam.frame_rate() as f32));
        let mut n = 0u64;
        loop {
            let item = cam.frame().and_then(|f| f.decode_image::<RgbFormat>()).map_err(|e| e.to_string()).map(|img| {
                let (w, h) = (img.width() as usize, img.height() as usize);
                Frame { rgb: img.into_raw(), width: w, height: h, index: n, captured_at_us: now_us(), truth: None }
            });
            n += 1;
            match tx.try_send(item) {
                Ok(()) | Err(TrySendError::Full(_)) => {}
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
    }

    pub fn open(index: u32) -> Result<Box<dyn FrameSource>, SourceError> {
        let (tx, rx) = sync_channel(2);
        let (ready_tx, ready_rx) = sync_channel(1);
        std::thread::Builder::new()
            .name(format!("camera-{index}"))
            .spawn(move || capture(index, tx, ready_tx))
            .map_err(|e| SourceError::Camera { index, message: e.to_string() })?;
        match ready_rx.recv() {
            Ok(Ok(fps)) => Ok(Box::new(CameraSource { index, frames: rx, fps })),
            Ok(Err(message)) => Err(SourceError::Camera { index, message }),
            Err(_) => Err(SourceError::Camera { index, message: "the capture thread ended".into() }),
        }
    }

    impl FrameSource for CameraSource {
        fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
            match self.frames.recv() {
                Ok(Ok(f)) => Ok(Some(f)),
                Ok(Err(message)) => Err(SourceError::Camera { index: self.index, message }),
                Err(_) => Ok(None),
            }
        }
        fn fps(&self) -> f32 {
            self.fps
        }
        fn describe(&self) -> String {
            format!("camera {}", self.index)
        }
    }
}

/// Opens camera `index`.
#[cfg(feature = "camera")]
pub fn open(index: u32) -> Result<Box<dyn FrameSource>, SourceError> {
    real::open(index)
}

/// Without the `camera` feature there is no camera to open.
#[cfg(not(feature = "camera"))]
pub fn open(index: u32) -> Result<Box<dyn FrameSource>, SourceError> {
    Err(SourceError::Camera {
        index,
        message: "this facepilot was built without cameras (cargo build --release --features camera)".into(),
    })
}
