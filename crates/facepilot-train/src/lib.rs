//! Training and evaluation of the GBA gesture network (DESIGN §3–4).
//!
//! Layout: [`clips`] (a data set in memory and the windows cut from its clips), [`train`] (one
//! run: Adam, early stopping, checkpoints, metrics), [`pretrain`] (frame pre-training), [`cv`] (folds and hold-outs), [`eval`]
//! (the report), [`plot`] (confusion matrix and training curves as PNG), [`error`].

pub mod clips;
pub mod cv;
pub mod error;
pub mod eval;
mod font;
pub mod plot;
pub mod pretrain;
pub mod train;

pub use clips::{Clip, ClipSet, Sampling};
pub use error::{Result, TrainError};
pub use eval::Evaluation;
pub use train::{EpochRecord, Init, Progress, RunData, RunOutcome, RunState, TrainOptions, train_run};
