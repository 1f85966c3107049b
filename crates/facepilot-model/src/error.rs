//! The model crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong building, loading or running the network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A safetensors file could not be parsed.
    #[error("{path}: not a valid safetensors file: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A weights file does not match the network (missing, extra, mis-shaped tensors).
    #[error("weights do not match the network:\n  {}", .problems.join("\n  "))]
    Mismatch {
        /// One line per problem, each naming its tensor.
        problems: Vec<String>,
    },
    /// The configuration cannot describe a network.
    #[error("invalid model config: {0}")]
    Config(String),
    /// A model folder without weights in it.
    #[error("{path}: {message}")]
    Folder {
        /// The folder.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// A model's weights or config that could not be loaded.
    #[error("loading {path}: {cause}")]
    Load {
        /// The weights file.
        path: PathBuf,
        /// Why not.
        cause: Box<ModelError>,
    },
    /// An input of the wrong shape.
    #[error("bad input shape: {0}")]
    Shape(String),
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, ModelError>;
