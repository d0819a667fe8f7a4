//! The one error type of the crate: every failure names the file, tensor or field it is about.

use std::path::PathBuf;

/// Errors of checkpoint loading, preprocessing and the forward pass.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// `config.json` (or another JSON file) is malformed or lacks a field.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the field.
        message: String,
    },
    /// A safetensors file could not be parsed or written.
    #[error("{path}: safetensors: {message}")]
    SafeTensors {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A tensor the model needs is not in the checkpoint.
    #[error("tensor `{name}` is missing from the checkpoint")]
    MissingTensor {
        /// The canonical (Hugging Face) tensor name.
        name: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor `{name}`: expected shape {expected:?}, found {found:?}")]
    ShapeMismatch {
        /// The canonical (Hugging Face) tensor name.
        name: String,
        /// The shape the configuration implies.
        expected: Vec<usize>,
        /// The shape stored in the file.
        found: Vec<usize>,
    },
    /// A tensor is stored in a dtype the loader does not read.
    #[error("tensor `{name}`: unsupported dtype {dtype}")]
    UnsupportedDtype {
        /// The tensor name.
        name: String,
        /// The stored dtype.
        dtype: String,
    },
    /// Two stored names map to the same canonical name (e.g. `visual.x` and `model.visual.x`).
    #[error("tensors `{first}` and `{second}` both map to `{canonical}`")]
    DuplicateTensor {
        /// The first stored name.
        first: String,
        /// The second stored name.
        second: String,
        /// The canonical name both map to.
        canonical: String,
    },
    /// Model inputs are inconsistent (wrong token counts, grid sizes, lengths, ...).
    #[error("invalid input: {0}")]
    Input(String),
    /// The tokenizer failed to load or to encode / decode.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    /// An image could not be preprocessed.
    #[error("image: {0}")]
    Image(String),
    /// A configuration whose settings do not fit together: `field` names the setting at fault (as in
    /// `config.json`, or the actor configuration's field) and the message names it too and says what it must
    /// be; `path` is the file the configuration was read from, when there is one.
    #[error("{}{message}", prefix(path))]
    InvalidConfig {
        /// The file, when the configuration was read from one.
        path: Option<PathBuf>,
        /// The setting at fault.
        field: String,
        /// What is wrong.
        message: String,
    },
}

impl ModelError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ModelError::Io { path: path.into(), source }
    }

    /// A [`ModelError::InvalidConfig`] without a file (attach one with [`ModelError::in_file`]).
    pub fn invalid_config(field: impl Into<String>, message: impl Into<String>) -> Self {
        ModelError::InvalidConfig { path: None, field: field.into(), message: message.into() }
    }

    /// The same error, attributed to the configuration file `path` (an invalid configuration without a file).
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        match self {
            ModelError::InvalidConfig { path: None, field, message } => {
                ModelError::InvalidConfig { path: Some(path.into()), field, message }
            }
            other => other,
        }
    }
}

/// `"{path}: "`, or nothing without a path.
fn prefix(path: &Option<PathBuf>) -> String {
    path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default()
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, ModelError>;
