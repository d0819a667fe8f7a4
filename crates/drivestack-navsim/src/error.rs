//! Errors of the NAVSIM readers: each names the file (and where it helps, the frame, key or layer) it is about.

use crate::pickle::PickleError;
use std::path::PathBuf;
use thiserror::Error;

/// Everything that can go wrong while reading NAVSIM / OpenScene / nuPlan data.
#[derive(Debug, Error)]
pub enum NavsimError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable pickle: {source}")]
    Pickle {
        path: PathBuf,
        #[source]
        source: PickleError,
    },
    /// The pickle decoded but does not hold an OpenScene log as expected.
    #[error("{path}: frame {frame}: key `{key}`: {message}")]
    LogField { path: PathBuf, frame: usize, key: String, message: String },
    #[error("{path}: {message}")]
    Log { path: PathBuf, message: String },
    #[error("{path}: sqlite: {source}")]
    Sqlite {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    /// A GPKG layer holds something this reader cannot decode (bad blob, unknown geometry type).
    #[error("{path}: layer `{layer}` feature {fid}: {message}")]
    Geometry { path: PathBuf, layer: String, fid: i64, message: String },
    #[error("{path}: {message}")]
    Map { path: PathBuf, message: String },
    /// A sensor file named by a log does not exist or cannot be decoded.
    #[error("sensor file {path}: {message}")]
    Sensor { path: PathBuf, message: String },
    #[error("{path}: scene filter: {message}")]
    Filter { path: PathBuf, message: String },
    #[error("scene {token}: {message}")]
    Scene { token: String, message: String },
    #[error(transparent)]
    Pdm(#[from] drivestack_pdm::PdmError),
    #[error(transparent)]
    Dataset(#[from] drivestack_scene::dataset::DatasetError),
    #[error("{path}: {message}")]
    Cache { path: PathBuf, message: String },
    /// A reference plan cannot be built from its inputs (e.g. a metric cache's PDM-Closed reference lacks a
    /// sample time).
    #[error("{plan} plan: {message}")]
    Plan { plan: &'static str, message: String },
}

/// Results of this crate.
pub type Result<T, E = NavsimError> = std::result::Result<T, E>;

impl NavsimError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        NavsimError::Io { path: path.into(), source }
    }
}
