//! The crate's errors: one enum per concern, each saying what is wrong and where.

use std::path::PathBuf;
use thiserror::Error;

/// A trajectory that is not a NAVSIM trajectory (8 finite poses at 0.5 s).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    #[error("trajectory has {found} poses, expected {expected}")]
    WrongLength { found: usize, expected: usize },
    #[error("trajectory interval is {found} s, expected {expected} s")]
    WrongInterval { found: f64, expected: f64 },
    #[error("trajectory pose {pose} is not finite")]
    NotFinite { pose: usize },
}

/// Why a token sequence is not a decodable action tail. Stage 2 gives such a candidate a driving reward of 0.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("action tail has {found} tokens, expected {expected}")]
    WrongLength { found: usize, expected: usize },
    #[error("token {slot} (id {id}) is not an action token")]
    OutOfVocabulary { slot: usize, id: u32 },
    #[error("token {slot} (id {id}) should be a scale token")]
    ExpectedScale { slot: usize, id: u32 },
    #[error("token {slot} (id {id}) should be a trajectory-code token")]
    ExpectedCode { slot: usize, id: u32 },
    #[error("segment {segment}: scale index {scale} or code index {code} is outside the codebook ({scales} scales, {codes} codes)")]
    OutOfCodebook { segment: usize, scale: u32, code: u32, scales: usize, codes: usize },
}

/// A codebook that cannot be built, read or written.
#[derive(Debug, Error)]
pub enum CodebookError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: missing (a codebook directory holds codebook.json and codebook.safetensors)", path.display())]
    Missing { path: PathBuf },
    #[error("{}: invalid JSON: {message}", path.display())]
    Json { path: PathBuf, message: String },
    #[error("{}: format {found:?} version {version} is not supported (expected {expected:?} version {expected_version})", path.display())]
    Format { path: PathBuf, found: String, version: u32, expected: &'static str, expected_version: u32 },
    #[error("{}: not a readable safetensors file: {message}", path.display())]
    Safetensors { path: PathBuf, message: String },
    #[error("{}: tensor {name:?}: {message}", path.display())]
    Tensor { path: PathBuf, name: String, message: String },
    #[error("{}: does not match {}: {message}", path.display(), metadata.display())]
    Mismatch { path: PathBuf, metadata: PathBuf, message: String },
    #[error("invalid codebook: {0}")]
    Invalid(String),
    /// The codebook's vocabulary layout is not valid.
    #[error("invalid codebook: {0}")]
    Vocabulary(VocabularyError),
}

/// An action-vocabulary layout that does not work ([`crate::Vocabulary::validate`]).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum VocabularyError {
    #[error("vocabulary needs scales and codes (has {scales} and {codes})")]
    NoActionTokens { scales: u32, codes: u32 },
    #[error("end id {end_id} is not inside the base vocabulary of {base} ids")]
    EndOutsideBase { end_id: u32, base: u32 },
    #[error("vocabulary size overflows u32")]
    Overflow { base: u32, scales: u32, codes: u32 },
}

/// A name that is not one of a fit setting's choices (`FromStr` of [`crate::ShapeDesign`] and
/// [`crate::ScaleBinning`]).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseChoiceError {
    #[error("unknown shape design {found:?} (kmeans, kdisk)")]
    ShapeDesign { found: String },
    #[error("unknown scale binning {found:?} (log, linear, quantile)")]
    ScaleBinning { found: String },
}

/// A codebook fit that cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FitError {
    #[error("no training trajectories")]
    Empty,
    #[error("training trajectory {index}: {source}")]
    Trajectory { index: usize, source: TrajectoryError },
    #[error("invalid fit configuration: {0}")]
    Config(String),
    #[error("only {moving} moving segments to fit {codes} codes")]
    TooFewSegments { moving: usize, codes: usize },
}

/// A token prefix that the action grammar does not accept.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum GrammarError {
    #[error("token {slot} (id {id}) is not allowed here")]
    Unexpected { slot: usize, id: u32 },
    #[error("the action tail is complete after {0} tokens and the end token")]
    Finished(usize),
}
