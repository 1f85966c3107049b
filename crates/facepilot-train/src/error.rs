//! The training crate's error type.

use std::path::PathBuf;

/// Everything that can stop training or evaluation, each naming what it is about.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The data folder could not be loaded.
    #[error(transparent)]
    Dataset(#[from] facepilot_data::dataset::DataError),
    /// The data is unusable for this run (too few clips, no subjects for a subject split, …).
    #[error("{0}")]
    Data(String),
    /// The model could not be built, loaded or saved.
    #[error(transparent)]
    Model(#[from] facepilot_model::ModelError),
    /// A file of the run could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The options contradict each other or the model.
    #[error("{0}")]
    Options(String),
}

/// Shorthand.
pub type Result<T> = std::result::Result<T, TrainError>;

/// Maps an I/O-ish error on `path` into [`TrainError::File`].
pub fn file_err<E: std::fmt::Display>(path: &std::path::Path) -> impl FnOnce(E) -> TrainError + '_ {
    move |e| TrainError::File { path: path.to_path_buf(), message: e.to_string() }
}
