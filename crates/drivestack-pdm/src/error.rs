//! Errors of the scorer: every one names the file (when there is one) and the field at fault.

use std::path::PathBuf;

/// What can go wrong reading a metric cache or scoring a trajectory. Bad input never panics.
#[derive(Debug, thiserror::Error)]
pub enum PdmError {
    /// The file could not be read or written.
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The JSON does not parse or does not match the metric-cache schema (`field` is the JSON path).
    #[error("{}field `{field}`: {message}", prefix(file))]
    Json { file: Option<PathBuf>, field: String, message: String },
    /// A value parsed but is not usable (non-finite, wrong length, inconsistent); `field` is the JSON path.
    #[error("{}field `{field}`: {message}", prefix(file))]
    Invalid { file: Option<PathBuf>, field: String, message: String },
}

impl PdmError {
    /// An [`PdmError::Invalid`] without a file (the caller may attach one with [`PdmError::in_file`]).
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        PdmError::Invalid { file: None, field: field.into(), message: message.into() }
    }

    /// The same error, attributed to `file` (when it has none yet).
    pub fn in_file(self, file: impl Into<PathBuf>) -> Self {
        match self {
            PdmError::Invalid { file: None, field, message } => {
                PdmError::Invalid { file: Some(file.into()), field, message }
            }
            PdmError::Json { file: None, field, message } => PdmError::Json { file: Some(file.into()), field, message },
            other => other,
        }
    }

    /// The JSON path of the offending field, when the error has one.
    pub fn field(&self) -> Option<&str> {
        match self {
            PdmError::Json { field, .. } | PdmError::Invalid { field, .. } => Some(field),
            PdmError::Io { .. } => None,
        }
    }
}

pub type Result<T, E = PdmError> = std::result::Result<T, E>;

fn prefix(file: &Option<PathBuf>) -> String {
    file.as_ref().map(|f| format!("{}: ", f.display())).unwrap_or_default()
}
