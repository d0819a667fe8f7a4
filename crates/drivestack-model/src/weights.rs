//! Safetensors weights: reading (f32, bf16, f16; one file or a sharded index), mapping the stored names to the
//! canonical Hugging Face names (`model.visual.*`, `model.language_model.*`, `lm_head.weight`), checked
//! extraction with errors naming the tensor and both shapes, and writing the same layout back.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::error::{ModelError, Result};

/// Storage dtype of a written checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreDtype {
    /// 32-bit float.
    F32,
    /// bfloat16 (round to nearest even, as `torch.Tensor.to(torch.bfloat16)`).
    Bf16,
}

/// One host tensor: shape and row-major f32 values (bf16 / f16 are widened exactly).
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl HostTensor {
    /// Builds a host tensor; the caller keeps `data.len() == shape.product()`.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        HostTensor { shape, data }
    }

    /// Copies a device tensor to the host.
    pub fn from_tensor<const D: usize>(t: Tensor<D>) -> Self {
        let shape = t.dims().to_vec();
        let data = t.try_into_vec_as::<f32>().expect("a float tensor reads back as f32");
        HostTensor { shape, data }
    }
}

/// Maps a stored name to the canonical Hugging Face name. Accepts the real checkpoint names and the
/// prefix-stripped exports (`visual.*`, `model.layers.*`, `model.embed_tokens.*`, `model.norm.*`,
/// `language_model.*`, bare `layers.*`).
pub fn canonical_name(name: &str) -> String {
    if name.starts_with("model.visual.") || name.starts_with("model.language_model.") || name == "lm_head.weight" {
        return name.to_string();
    }
    if let Some(rest) = name.strip_prefix("visual.") {
        return format!("model.visual.{rest}");
    }
    if let Some(rest) = name.strip_prefix("language_model.model.") {
        return format!("model.language_model.{rest}");
    }
    if let Some(rest) = name.strip_prefix("language_model.") {
        if rest == "lm_head.weight" {
            return rest.to_string();
        }
        return format!("model.language_model.{rest}");
    }
    if let Some(rest) = name.strip_prefix("model.") {
        return format!("model.language_model.{rest}");
    }
    if name.starts_with("layers.") || name.starts_with("embed_tokens.") || name.starts_with("norm.") {
        return format!("model.language_model.{name}");
    }
    name.to_string()
}

/// All tensors of a checkpoint under their canonical names.
#[derive(Debug, Clone, Default)]
pub struct WeightMap {
    tensors: BTreeMap<String, (String, HostTensor)>,
}

fn st_err(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::SafeTensors { path: path.to_path_buf(), message: e.to_string() }
}

fn to_f32(name: &str, dtype: Dtype, bytes: &[u8]) -> Result<Vec<f32>> {
    let pairs = |n: usize| bytes.chunks_exact(n);
    Ok(match dtype {
        Dtype::F32 => pairs(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        Dtype::BF16 => pairs(2).map(|c| half::bf16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32()).collect(),
        Dtype::F16 => pairs(2).map(|c| half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32()).collect(),
        Dtype::F64 => {
            pairs(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32).collect()
        }
        Dtype::I64 => {
            pairs(8).map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32).collect()
        }
        Dtype::I32 => pairs(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32).collect(),
        Dtype::U8 | Dtype::BOOL => bytes.iter().map(|&b| b as f32).collect(),
        other => return Err(ModelError::UnsupportedDtype { name: name.to_string(), dtype: format!("{other:?}") }),
    })
}

/// Reads every tensor of one safetensors file as f32 under its stored name.
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, HostTensor>> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| st_err(path, e))?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let data = to_f32(&name, view.dtype(), view.data())?;
        out.insert(name, HostTensor::new(view.shape().to_vec(), data));
    }
    Ok(out)
}

/// Reads the raw integer values of one tensor (for `input_ids`, `image_grid_thw`, ...), any integer dtype.
pub fn read_i64(path: &Path, name: &str) -> Result<Option<(Vec<usize>, Vec<i64>)>> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| st_err(path, e))?;
    let view = match st.tensor(name) {
        Ok(v) => v,
        Err(_) => return Ok(None),
    };
    let b = view.data();
    let vals: Vec<i64> = match view.dtype() {
        Dtype::I64 => {
            b.chunks_exact(8).map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect()
        }
        Dtype::I32 => b.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect(),
        Dtype::U32 => b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect(),
        Dtype::U8 | Dtype::BOOL => b.iter().map(|&x| x as i64).collect(),
        Dtype::I8 => b.iter().map(|&x| x as i8 as i64).collect(),
        other => return Err(ModelError::UnsupportedDtype { name: name.to_string(), dtype: format!("{other:?}") }),
    };
    Ok(Some((view.shape().to_vec(), vals)))
}

impl WeightMap {
    /// Builds a map from stored names, canonicalising them; two names with one canonical form are an error.
    pub fn from_stored(stored: BTreeMap<String, HostTensor>) -> Result<Self> {
        let mut tensors: BTreeMap<String, (String, HostTensor)> = BTreeMap::new();
        for (name, t) in stored {
            let canonical = canonical_name(&name);
            if let Some((first, _)) = tensors.get(&canonical) {
                return Err(ModelError::DuplicateTensor { first: first.clone(), second: name, canonical });
            }
            tensors.insert(canonical, (name, t));
        }
        Ok(WeightMap { tensors })
    }

    /// Loads `model.safetensors`, or the shards of `model.safetensors.index.json`, of a checkpoint directory.
    pub fn load_dir(dir: &Path) -> Result<Self> {
        let single = dir.join("model.safetensors");
        if single.exists() {
            return Self::from_stored(read_safetensors(&single)?);
        }
        let index = dir.join("model.safetensors.index.json");
        let text = std::fs::read_to_string(&index).map_err(|e| ModelError::io(&index, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ModelError::Config { path: index.clone(), message: format!("invalid JSON: {e}") })?;
        let map = v
            .get("weight_map")
            .and_then(|m| m.as_object())
            .ok_or_else(|| ModelError::Config { path: index.clone(), message: "weight_map: missing".into() })?;
        let mut files: Vec<PathBuf> = map.values().filter_map(|f| f.as_str()).map(|f| dir.join(f)).collect();
        files.sort();
        files.dedup();
        let mut all = BTreeMap::new();
        for f in files {
            all.extend(read_safetensors(&f)?);
        }
        Self::from_stored(all)
    }

    /// Inserts a tensor under its canonical name.
    pub fn insert(&mut self, name: &str, t: HostTensor) {
        let canonical = canonical_name(name);
        self.tensors.insert(canonical, (name.to_string(), t));
    }

    /// Whether a canonical name is present.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The canonical names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// The host tensor under a canonical name, checked against the expected shape.
    pub fn get(&self, name: &str, expected: &[usize]) -> Result<&HostTensor> {
        let (_, t) = self.tensors.get(name).ok_or_else(|| ModelError::MissingTensor { name: name.to_string() })?;
        if t.shape != expected {
            return Err(ModelError::ShapeMismatch {
                name: name.to_string(),
                expected: expected.to_vec(),
                found: t.shape.clone(),
            });
        }
        Ok(t)
    }

    /// A device tensor under a canonical name, checked against the expected shape.
    pub fn tensor<const D: usize>(&self, name: &str, expected: [usize; D], device: &Device) -> Result<Tensor<D>> {
        let t = self.get(name, &expected)?;
        Ok(Tensor::from_data(TensorData::new(t.data.clone(), expected), device))
    }

    /// A PyTorch `[out, in]` matrix returned transposed as `[in, out]` (the layout the forward multiplies by).
    pub fn matrix_t(&self, name: &str, out: usize, inp: usize, device: &Device) -> Result<Tensor<2>> {
        let t = self.get(name, &[out, inp])?;
        Ok(Tensor::from_data(TensorData::new(transpose(&t.data, out, inp), [inp, out]), device))
    }

    /// `(canonical name, tensor)` pairs, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &HostTensor)> {
        self.tensors.iter().map(|(k, (_, t))| (k.as_str(), t))
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether there are no tensors.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
}

/// Transposes a row-major `[rows, cols]` matrix.
pub fn transpose(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; data.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = data[r * cols + c];
        }
    }
    out
}

/// Rounds an f32 to bf16 (nearest even), as the writer stores it.
pub fn round_bf16(x: f32) -> f32 {
    half::bf16::from_f32(x).to_f32()
}

/// Writes named host tensors to one safetensors file (names as given, sorted), atomically
/// (a temporary name, then a rename).
pub fn write_safetensors(path: &Path, tensors: &BTreeMap<String, HostTensor>, dtype: StoreDtype) -> Result<()> {
    let mut bufs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let bytes: Vec<u8> = match dtype {
            StoreDtype::F32 => t.data.iter().flat_map(|x| x.to_le_bytes()).collect(),
            StoreDtype::Bf16 => t.data.iter().flat_map(|&x| half::bf16::from_f32(x).to_bits().to_le_bytes()).collect(),
        };
        bufs.push((name.clone(), t.shape.clone(), bytes));
    }
    let st_dtype = match dtype {
        StoreDtype::F32 => Dtype::F32,
        StoreDtype::Bf16 => Dtype::BF16,
    };
    let views = bufs
        .iter()
        .map(|(n, s, b)| {
            safetensors::tensor::TensorView::new(st_dtype, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| st_err(path, e))
        })
        .collect::<Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, None).map_err(|e| st_err(path, e))?;
    write_atomic(path, &bytes)
}

/// Writes named f32 / i64 tensors (an `inspect` output file). Integers are stored as I64.
pub fn write_mixed_safetensors(
    path: &Path,
    floats: &BTreeMap<String, HostTensor>,
    ints: &BTreeMap<String, (Vec<usize>, Vec<i64>)>,
) -> Result<()> {
    let mut bufs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in floats {
        bufs.push((name.clone(), Dtype::F32, t.shape.clone(), t.data.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    for (name, (shape, vals)) in ints {
        bufs.push((name.clone(), Dtype::I64, shape.clone(), vals.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    let views = bufs
        .iter()
        .map(|(n, d, s, b)| {
            safetensors::tensor::TensorView::new(*d, s.clone(), b).map(|v| (n.clone(), v)).map_err(|e| st_err(path, e))
        })
        .collect::<Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, None).map_err(|e| st_err(path, e))?;
    write_atomic(path, &bytes)
}

/// Writes bytes to `path` atomically (the workspace's one writer, `drivestack_scene::dataset::write_atomically`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    drivestack_scene::dataset::write_atomically(path, bytes).map_err(|e| ModelError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_names_accept_real_and_stripped_exports() {
        let cases = [
            ("model.visual.blocks.0.attn.qkv.weight", "model.visual.blocks.0.attn.qkv.weight"),
            ("visual.blocks.0.attn.qkv.weight", "model.visual.blocks.0.attn.qkv.weight"),
            ("model.language_model.norm.weight", "model.language_model.norm.weight"),
            ("model.layers.3.mlp.up_proj.weight", "model.language_model.layers.3.mlp.up_proj.weight"),
            ("model.embed_tokens.weight", "model.language_model.embed_tokens.weight"),
            ("model.norm.weight", "model.language_model.norm.weight"),
            ("language_model.layers.0.input_layernorm.weight", "model.language_model.layers.0.input_layernorm.weight"),
            ("lm_head.weight", "lm_head.weight"),
        ];
        for (stored, want) in cases {
            assert_eq!(canonical_name(stored), want, "{stored}");
        }
    }

    #[test]
    fn the_real_checkpoint_name_lists_are_canonical() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/qwen3vl-tiny/checkpoint-names");
        for file in ["weights_qwen3vl_2b.txt", "weights_qwen3vl_4b.txt", "weights_tiny.txt"] {
            let text = std::fs::read_to_string(dir.join(file)).expect("name list");
            let mut n = 0;
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                let name = line.split_whitespace().next().expect("name");
                if name.contains('.') {
                    assert_eq!(canonical_name(name), name, "{file}: {name}");
                    n += 1;
                }
            }
            assert!(n > 100, "{file}: {n} names");
        }
    }

    #[test]
    fn duplicates_and_shapes_are_named_in_errors() {
        let mut m = BTreeMap::new();
        m.insert("visual.pos_embed.weight".to_string(), HostTensor::new(vec![2], vec![0.0, 1.0]));
        m.insert("model.visual.pos_embed.weight".to_string(), HostTensor::new(vec![2], vec![0.0, 1.0]));
        let e = WeightMap::from_stored(m).unwrap_err();
        assert!(e.to_string().contains("model.visual.pos_embed.weight"), "{e}");

        let mut w = WeightMap::default();
        w.insert("model.norm.weight", HostTensor::new(vec![3], vec![1.0; 3]));
        let e = w.get("model.language_model.norm.weight", &[4]).unwrap_err();
        assert_eq!(e.to_string(), "tensor `model.language_model.norm.weight`: expected shape [4], found [3]");
        let e = w.get("model.language_model.embed_tokens.weight", &[4, 2]).unwrap_err();
        assert!(e.to_string().contains("`model.language_model.embed_tokens.weight` is missing"), "{e}");
    }

    #[test]
    fn bf16_write_read_rounds_to_nearest_even() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("w.safetensors");
        let vals = vec![1.0f32, 1.003_906_3, 1.011_718_8, -3.25, 1e-8];
        let mut m = BTreeMap::new();
        m.insert("a".to_string(), HostTensor::new(vec![5], vals.clone()));
        write_safetensors(&p, &m, StoreDtype::Bf16).expect("write");
        let back = read_safetensors(&p).expect("read");
        let want: Vec<f32> = vals.iter().map(|&x| round_bf16(x)).collect();
        assert_eq!(back["a"].data, want);
        // 1 + 2^-8 is a tie between 1 and 1 + 2^-7: nearest even keeps 1.
        assert_eq!(want[1], 1.0);
        assert_eq!(want[2], 1.015625);
    }
}
