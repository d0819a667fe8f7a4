//! The crate's error type.

use std::path::PathBuf;

/// What can go wrong when writing pictures.
#[derive(Debug, thiserror::Error)]
pub enum RasterError {
    /// A file-system operation on `path` failed.
    #[error("{op} {path}: {source}")]
    Io {
        op: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The PNG encoder rejected the image (for example a zero-sized one).
    #[error("encoding PNG {path}: {source}")]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// An input array does not have the size its shape says.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape { what: &'static str, expected: usize, got: usize },
    /// The path has no file name to write to.
    #[error("not a file path: {0}")]
    NotAFile(PathBuf),
}
