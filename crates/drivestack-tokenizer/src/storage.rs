//! The codebook on disk: a directory with `codebook.safetensors` (tensors `scales` F64 [N] and `shapes` F64
//! [K, 2, 3] as (x, y, ψ) per pose) and `codebook.json` (format name and version, the token layout, encoder
//! settings, how it was fitted, and the SHA-256 of the tensor file). Both files are written atomically
//! (temporary name, fsync, rename), tensors first, so a directory with a readable `codebook.json` always has
//! the tensor file that it describes. Reading checks every field against the tensors and says which file and
//! what is wrong.

use crate::codebook::Codebook;
use crate::error::CodebookError;
use crate::fit::{FitConfig, FitReport};
use crate::segment::{Shape, POSES_PER_SEGMENT, SEGMENTS, SEGMENT_SECONDS};
use crate::vocab::Vocabulary;
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

/// File holding the metadata.
pub const METADATA_FILE: &str = "codebook.json";
/// File holding the tensors.
pub const TENSORS_FILE: &str = "codebook.safetensors";
/// The `format` value of `codebook.json`.
pub const FORMAT_NAME: &str = "drivestack-codebook";
/// The format version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// `codebook.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodebookMetadata {
    pub format: String,
    pub format_version: u32,
    pub tensors_file: String,
    /// Hex SHA-256 of the tensor file.
    pub tensors_sha256: String,
    pub segments: usize,
    pub poses_per_segment: usize,
    pub segment_seconds: f64,
    pub num_scales: usize,
    pub num_codes: usize,
    pub heading_weight: f64,
    pub beam_width: usize,
    pub vocabulary: Vocabulary,
    /// How the codebook was fitted (absent for hand-built codebooks).
    pub fit: Option<FitInfo>,
}

/// Provenance of a fitted codebook.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitInfo {
    pub config: FitConfig,
    pub report: FitReport,
    /// The split the trajectories came from.
    pub split: Option<String>,
    /// A description of the training data (e.g. the dataset's generator and seed), free text.
    pub data: Option<String>,
}

/// A codebook with its token layout and provenance: what a codebook directory holds.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCodebook {
    pub codebook: Codebook,
    pub vocabulary: Vocabulary,
    pub fit: Option<FitInfo>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CodebookError + '_ {
    move |source| CodebookError::Io { path: path.to_path_buf(), source }
}

/// Writes `bytes` to `path` atomically (the workspace's one writer).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CodebookError> {
    drivestack_scene::dataset::write_atomically(path, bytes).map_err(io(path))
}

fn f64_bytes(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values.into_iter().flat_map(f64::to_le_bytes).collect()
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Serializes the tensors (deterministic bytes: one metadata entry, tensors sorted by name).
fn tensor_bytes(cb: &Codebook) -> Result<Vec<u8>, CodebookError> {
    let scales = f64_bytes(cb.scales().iter().copied());
    let shapes = f64_bytes(cb.shapes().iter().flat_map(|s| s.to_array()));
    let err = |e: safetensors::SafeTensorError| CodebookError::Invalid(format!("cannot serialize tensors: {e}"));
    let views = vec![
        ("scales", TensorView::new(Dtype::F64, vec![cb.num_scales()], &scales).map_err(err)?),
        ("shapes", TensorView::new(Dtype::F64, vec![cb.num_codes(), POSES_PER_SEGMENT, 3], &shapes).map_err(err)?),
    ];
    let info = HashMap::from([("format".to_string(), format!("{FORMAT_NAME}/{FORMAT_VERSION}"))]);
    safetensors::serialize(views, Some(info)).map_err(err)
}

/// Writes a codebook directory (created if absent; existing codebook files are replaced atomically).
pub fn save(dir: impl AsRef<Path>, stored: &StoredCodebook) -> Result<(), CodebookError> {
    let dir = dir.as_ref();
    let cb = &stored.codebook;
    stored.vocabulary.validate().map_err(CodebookError::Vocabulary)?;
    if stored.vocabulary.scales as usize != cb.num_scales() || stored.vocabulary.codes as usize != cb.num_codes() {
        return Err(CodebookError::Invalid(format!(
            "vocabulary has {} scales and {} codes, the codebook {} and {}",
            stored.vocabulary.scales,
            stored.vocabulary.codes,
            cb.num_scales(),
            cb.num_codes()
        )));
    }
    fs::create_dir_all(dir).map_err(io(dir))?;
    let tensors = tensor_bytes(cb)?;
    let meta = CodebookMetadata {
        format: FORMAT_NAME.to_string(),
        format_version: FORMAT_VERSION,
        tensors_file: TENSORS_FILE.to_string(),
        tensors_sha256: sha256_hex(&tensors),
        segments: SEGMENTS,
        poses_per_segment: POSES_PER_SEGMENT,
        segment_seconds: SEGMENT_SECONDS,
        num_scales: cb.num_scales(),
        num_codes: cb.num_codes(),
        heading_weight: cb.heading_weight(),
        beam_width: cb.beam_width(),
        vocabulary: stored.vocabulary,
        fit: stored.fit.clone(),
    };
    let mut json = serde_json::to_string_pretty(&meta)
        .map_err(|e| CodebookError::Invalid(format!("cannot serialize metadata: {e}")))?;
    json.push('\n');
    write_atomic(&dir.join(TENSORS_FILE), &tensors)?;
    write_atomic(&dir.join(METADATA_FILE), json.as_bytes())
}

fn read_file(path: &Path) -> Result<Vec<u8>, CodebookError> {
    match fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(CodebookError::Missing { path: path.to_path_buf() }),
        Err(source) => Err(CodebookError::Io { path: path.to_path_buf(), source }),
    }
}

/// Reads and checks a codebook directory.
pub fn load(dir: impl AsRef<Path>) -> Result<StoredCodebook, CodebookError> {
    let dir = dir.as_ref();
    let meta_path = dir.join(METADATA_FILE);
    let text = read_file(&meta_path)?;
    let value: serde_json::Value = serde_json::from_slice(&text)
        .map_err(|e| CodebookError::Json { path: meta_path.clone(), message: e.to_string() })?;
    // Check the format before the fields, so that a future version is reported as such.
    let format = value.get("format").and_then(|v| v.as_str()).unwrap_or("").to_string();
    let version = value.get("format_version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
    if format != FORMAT_NAME || version != FORMAT_VERSION {
        return Err(CodebookError::Format {
            path: meta_path,
            found: format,
            version,
            expected: FORMAT_NAME,
            expected_version: FORMAT_VERSION,
        });
    }
    let meta: CodebookMetadata = serde_json::from_value(value)
        .map_err(|e| CodebookError::Json { path: meta_path.clone(), message: e.to_string() })?;
    let mismatch_meta = |m: String| CodebookError::Json { path: meta_path.clone(), message: m };
    if meta.segments != SEGMENTS
        || meta.poses_per_segment != POSES_PER_SEGMENT
        || meta.segment_seconds != SEGMENT_SECONDS
    {
        return Err(mismatch_meta(format!(
            "layout {} segments × {} poses × {} s differs from this build's {SEGMENTS} × {POSES_PER_SEGMENT} × {SEGMENT_SECONDS}",
            meta.segments, meta.poses_per_segment, meta.segment_seconds
        )));
    }
    if meta.tensors_file != TENSORS_FILE {
        return Err(mismatch_meta(format!("tensors_file is {:?}, expected {TENSORS_FILE:?}", meta.tensors_file)));
    }
    meta.vocabulary.validate().map_err(|m| mismatch_meta(format!("vocabulary: {m}")))?;
    if meta.vocabulary.scales as usize != meta.num_scales || meta.vocabulary.codes as usize != meta.num_codes {
        return Err(mismatch_meta("vocabulary sizes differ from num_scales / num_codes".into()));
    }

    let tensor_path = dir.join(TENSORS_FILE);
    let bytes = read_file(&tensor_path)?;
    let mismatch =
        |m: String| CodebookError::Mismatch { path: tensor_path.clone(), metadata: meta_path.clone(), message: m };
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| CodebookError::Safetensors { path: tensor_path.clone(), message: e.to_string() })?;
    let digest = sha256_hex(&bytes);
    let scales = read_f64(&st, &tensor_path, "scales", &[meta.num_scales]).map_err(|e| relabel(e, &mismatch))?;
    let shapes = read_f64(&st, &tensor_path, "shapes", &[meta.num_codes, POSES_PER_SEGMENT, 3])
        .map_err(|e| relabel(e, &mismatch))?;
    if digest != meta.tensors_sha256 {
        return Err(mismatch(format!("SHA-256 is {digest}, the metadata records {}", meta.tensors_sha256)));
    }
    let shapes = shapes.chunks_exact(6).map(|c| Shape::from_array([c[0], c[1], c[2], c[3], c[4], c[5]])).collect();
    let codebook = Codebook::with_encoder(scales, shapes, meta.heading_weight, meta.beam_width).map_err(|e| {
        CodebookError::Tensor { path: tensor_path.clone(), name: "scales/shapes".into(), message: e.to_string() }
    })?;
    Ok(StoredCodebook { codebook, vocabulary: meta.vocabulary, fit: meta.fit })
}

/// A shape difference against the metadata is a mismatch; other tensor problems stay as they are.
fn relabel(e: CodebookError, mismatch: &impl Fn(String) -> CodebookError) -> CodebookError {
    match e {
        CodebookError::Tensor { name, message, .. } if message.starts_with("shape") => {
            mismatch(format!("tensor {name:?}: {message}"))
        }
        other => other,
    }
}

fn read_f64(st: &SafeTensors<'_>, path: &Path, name: &str, shape: &[usize]) -> Result<Vec<f64>, CodebookError> {
    let tensor_err = |message: String| CodebookError::Tensor { path: path.to_path_buf(), name: name.into(), message };
    let t = st.tensor(name).map_err(|_| tensor_err("missing".into()))?;
    if t.dtype() != Dtype::F64 {
        return Err(tensor_err(format!("dtype {:?}, expected F64", t.dtype())));
    }
    if t.shape() != shape {
        return Err(tensor_err(format!("shape {:?}, expected {shape:?}", t.shape())));
    }
    Ok(t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8-byte chunks"))).collect())
}

/// Paths of a codebook directory's files (for messages and tools).
pub fn files(dir: impl AsRef<Path>) -> [PathBuf; 2] {
    let dir = dir.as_ref();
    [dir.join(METADATA_FILE), dir.join(TENSORS_FILE)]
}
