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
    /// A setting is out of range: `setting` names it as in the TOML config (`schedule.lr`), `found` is its
    /// value and `expected` what it must be.
    #[error("{setting} is {found}, expected {expected}")]
    Setting {
        /// The setting.
        setting: &'static str,
        /// Its value.
        found: String,
        /// What it must be.
        expected: &'static str,
    },
    /// Settings that do not fit together: `settings` names them, the message says what is expected.
    #[error("{message}")]
    Settings {
        /// The settings, as in the TOML config.
        settings: Vec<&'static str>,
        /// What is wrong and what is expected.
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
    /// A [`TrainError::Setting`]: `setting` is `found`, `expected` is what it must be.
    pub fn setting(setting: &'static str, found: impl ToString, expected: &'static str) -> Self {
        TrainError::Setting { setting, found: found.to_string(), expected }
    }
    /// A malformed file.
    pub fn file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        TrainError::File { path: path.into(), message: message.into() }
    }
}

/// The room's result.
pub type Result<T> = std::result::Result<T, TrainError>;
