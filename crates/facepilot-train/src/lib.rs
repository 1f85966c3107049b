//! Training and evaluation of the GBA gesture network (DESIGN §3–4).
//!
//! Layout, in the order of a run's data: [`clips`] (a data set in memory and the windows cut
//! from its clips), [`step`] (a batch, its weighted loss and sharded gradients, an Adam step),
//! [`pretrain`] (frame pre-training), [`train`] (one run: epochs, early stopping, checkpoints),
//! [`metrics`] (`metrics.csv`), [`predict`] (a model's logits on the evaluation windows),
//! [`cv`] (folds, hold-outs and k-fold cross-validation), [`eval`] (the report), [`adapt`]
//! (BatchNorm statistics measured again on real faces), [`plot`]
//! (confusion matrix, training curves, per-class bars and latency histograms as PNG, by plotters), [`error`].

pub mod adapt;
pub mod clips;
pub mod cv;
pub mod error;
pub mod eval;
pub mod metrics;
pub mod plot;
pub mod predict;
pub mod pretrain;
pub mod step;
pub mod train;

pub use clips::{Clip, ClipSet, Sampling};
pub use error::{Result, TrainError};
pub use eval::Evaluation;
pub use metrics::EpochRecord;
pub use predict::{predict_windows, predict_windows_earlier};
pub use train::{Init, Progress, RunData, RunOutcome, RunState, TimeBudget, TrainOptions, train_run};
