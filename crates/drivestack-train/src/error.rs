//! The training room's error: every variant names the file or the setting at fault.

use std::path::PathBuf;

/// Errors of `drivestack-train`.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad input data or settings (the message names the item and what was expected).
    #[error("{0}")]
    Input(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A file exists but is not what it should be (truncated, wrong format version, bad field).
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// The run directory cannot be resumed with these settings (the message names the difference).
    #[error("{dir}: {message}")]
    Run {
        /// The run directory.
        dir: PathBuf,
        /// Why.
        message: String,
    },
    /// The model room failed.
    #[error(transparent)]
    Model(#[from] drivestack_model::ModelError),
    /// The dataset failed.
    #[error(transparent)]
    Dataset(#[from] drivestack_scene::dataset::DatasetError),
}

impl TrainError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainError::Io { path: path.into(), source }
    }
    /// A malformed file.
    pub fn file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        TrainError::File { path: path.into(), message: message.into() }
    }
}

/// The room's result.
pub type Result<T> = std::result::Result<T, TrainError>;
