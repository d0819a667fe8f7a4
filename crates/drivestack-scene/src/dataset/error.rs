//! Errors of the dataset format. Each names the file it is about; parse errors also name the field.

use std::fmt;
use std::path::{Path, PathBuf};

/// Why a dataset file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An I/O error on a file or directory.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid JSON of the expected shape (or is truncated).
    #[error("{}: {}", path.display(), ParseDetail { field: field.as_deref(), message, line: *line, column: *column, truncated: *truncated })]
    Parse {
        path: PathBuf,
        /// Path of the offending field inside the file (`scene.frames[2].ego.pose`), when known.
        field: Option<String>,
        /// serde's message, without the position.
        message: String,
        line: usize,
        column: usize,
        /// The parser hit the end of the file: the file looks truncated.
        truncated: bool,
    },
    /// The file is of another kind (`format` differs).
    #[error("{}: field `format`: expected \"{expected}\", found \"{found}\"", path.display())]
    WrongFormat { path: PathBuf, expected: &'static str, found: String },
    /// The file is of another format version.
    #[error("{}: field `format_version`: format_version {found}, this build reads {supported}", path.display())]
    WrongVersion { path: PathBuf, found: u64, supported: u32 },
    /// The writer's target directory is not empty and overwriting was not asked for.
    #[error("{}: directory is not empty; pass overwrite to replace the dataset in it", path.display())]
    NotEmpty { path: PathBuf },
    /// The directory has no manifest.
    #[error("{}: no manifest.json: not a dataset, or one whose writer did not finish", path.display())]
    MissingManifest { path: PathBuf },
    /// Content that parses but breaks a rule of the format (also what the writer refuses); `field` is empty when
    /// the problem is the file as a whole.
    #[error("{}: {}", path.display(), with_field(field, message))]
    Invalid { path: PathBuf, field: String, message: String },
    /// Several rule violations in one file (the writer refuses a scene or map with all of them listed).
    #[error("{}: {}", path.display(), problems.iter().map(|(f, m)| with_field(f, m)).collect::<Vec<_>>().join("; "))]
    InvalidMany { path: PathBuf, problems: Vec<(String, String)> },
    /// No scene of that token in the manifest.
    #[error("{}: no scene with token `{token}`", path.display())]
    UnknownScene { path: PathBuf, token: String },
    /// No map of that name in the manifest.
    #[error("{}: no map named `{name}`", path.display())]
    UnknownMap { path: PathBuf, name: String },
    /// No split of that name in the manifest.
    #[error("{}: no split named `{split}` (splits: {})", path.display(), known.join(", "))]
    UnknownSplit { path: PathBuf, split: String, known: Vec<String> },
    /// A value could not be serialized.
    #[error("{}: cannot serialize: {message}", path.display())]
    Serialize { path: PathBuf, message: String },
}

impl DatasetError {
    /// The file or directory the error is about.
    pub fn path(&self) -> &Path {
        match self {
            DatasetError::Io { path, .. }
            | DatasetError::Parse { path, .. }
            | DatasetError::WrongFormat { path, .. }
            | DatasetError::WrongVersion { path, .. }
            | DatasetError::NotEmpty { path }
            | DatasetError::MissingManifest { path }
            | DatasetError::Invalid { path, .. }
            | DatasetError::InvalidMany { path, .. }
            | DatasetError::UnknownScene { path, .. }
            | DatasetError::UnknownMap { path, .. }
            | DatasetError::UnknownSplit { path, .. }
            | DatasetError::Serialize { path, .. } => path,
        }
    }

    /// The field inside the file the error is about, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            DatasetError::Parse { field, .. } => field.as_deref(),
            DatasetError::WrongFormat { .. } => Some("format"),
            DatasetError::WrongVersion { .. } => Some("format_version"),
            DatasetError::Invalid { field, .. } => Some(field.as_str()).filter(|f| !f.is_empty()),
            DatasetError::InvalidMany { problems, .. } => problems.first().map(|(f, _)| f.as_str()),
            _ => None,
        }
    }

    /// The message without the file path (and without the field, which [`DatasetError::field`] gives).
    pub fn message(&self) -> String {
        match self {
            DatasetError::Io { source, .. } => source.to_string(),
            DatasetError::Parse { message, line, column, truncated, .. } => {
                ParseDetail { field: None, message, line: *line, column: *column, truncated: *truncated }.to_string()
            }
            DatasetError::WrongFormat { expected, found, .. } => format!("expected \"{expected}\", found \"{found}\""),
            DatasetError::WrongVersion { found, supported, .. } => {
                format!("format_version {found}, this build reads {supported}")
            }
            DatasetError::Invalid { message, .. } => message.clone(),
            DatasetError::InvalidMany { problems, .. } => {
                problems.iter().map(|(f, m)| with_field(f, m)).collect::<Vec<_>>().join("; ")
            }
            other => {
                let full = other.to_string();
                let prefix = format!("{}: ", other.path().display());
                full.strip_prefix(&prefix).map(str::to_string).unwrap_or(full)
            }
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io { path: path.into(), source }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        DatasetError::Invalid { path: path.into(), field: field.into(), message: message.into() }
    }
}

/// "field `f`: message", or the message alone when there is no field.
fn with_field(field: &str, message: &str) -> String {
    if field.is_empty() {
        message.to_string()
    } else {
        format!("field `{field}`: {message}")
    }
}

/// The part of a parse error after the file name.
struct ParseDetail<'a> {
    field: Option<&'a str>,
    message: &'a str,
    line: usize,
    column: usize,
    truncated: bool,
}

impl fmt::Display for ParseDetail<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(field) = self.field {
            write!(f, "field `{field}`: ")?;
        }
        if self.truncated {
            write!(
                f,
                "unexpected end of file at line {} column {} — the file looks truncated ({})",
                self.line, self.column, self.message
            )
        } else if self.line > 0 {
            write!(f, "{} at line {} column {}", self.message, self.line, self.column)
        } else {
            f.write_str(self.message)
        }
    }
}
