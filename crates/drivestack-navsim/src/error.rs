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
    /// A GPKG layer holds a geometry the map cannot use (wrong or empty geometry type).
    #[error("{path}: layer `{layer}` feature {fid}: {message}")]
    Geometry { path: PathBuf, layer: String, fid: i64, message: String },
    /// A GPKG feature's geometry blob cannot be decoded (bad blob, unknown geometry type). `error` is in the
    /// message, so it is not also the error's `source` (a chain printed in full would repeat it).
    #[error("{path}: layer `{layer}` feature {fid}: {error}")]
    GeometryBlob { path: PathBuf, layer: String, fid: i64, error: BlobError },
    #[error("{path}: {message}")]
    Map { path: PathBuf, message: String },
    /// A sensor file named by a log does not exist or cannot be decoded.
    #[error("sensor file {path}: {message}")]
    Sensor { path: PathBuf, message: String },
    /// A navsim scene-filter yaml this reader does not understand: `path` is the file (`None` for text parsed
    /// on its own), `line` the 1-based line and `key` the setting at fault, where the problem has them.
    #[error("{}scene filter: {}{message}", prefix(path), location(line, key))]
    Filter { path: Option<PathBuf>, line: Option<usize>, key: Option<String>, message: String },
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

    /// The same error, attributed to the file `path` where it has a file and none yet.
    pub(crate) fn in_file(self, path: impl Into<PathBuf>) -> Self {
        match self {
            NavsimError::Filter { path: None, line, key, message } => {
                NavsimError::Filter { path: Some(path.into()), line, key, message }
            }
            other => other,
        }
    }
}

/// Why a GeoPackage geometry blob (GeoPackage header, then ISO / extended WKB) cannot be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BlobError {
    #[error("not a GeoPackage geometry blob (no 'GP' magic)")]
    NotGeoPackage,
    #[error("invalid envelope indicator {indicator}")]
    Envelope { indicator: u8 },
    #[error("truncated GeoPackage header")]
    TruncatedHeader,
    /// The WKB ends before the `wanted` bytes at byte `at` of the WKB.
    #[error("truncated WKB")]
    Truncated { at: usize, wanted: usize },
    #[error("WKB count {count} exceeds the blob")]
    Count { count: usize },
    #[error("invalid WKB byte order {byte}")]
    ByteOrder { byte: u8 },
    #[error("unknown WKB geometry type {code}")]
    UnknownType { code: u32 },
    #[error("unsupported geometry type GeometryCollection")]
    GeometryCollection,
    /// A MultiPoint / MultiLineString / MultiPolygon (WKB type `multi`) holds a part of another type.
    #[error("a Multi geometry (type {multi}) holds another type")]
    MixedMulti { multi: u32 },
}

/// `"{path}: "`, or nothing without a path.
fn prefix(path: &Option<PathBuf>) -> String {
    path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default()
}

/// `"line {line}: `{key}`: "`, with the parts there are.
fn location(line: &Option<usize>, key: &Option<String>) -> String {
    let line = line.map(|l| format!("line {l}: ")).unwrap_or_default();
    let key = key.as_ref().map(|k| format!("`{k}`: ")).unwrap_or_default();
    line + &key
}
