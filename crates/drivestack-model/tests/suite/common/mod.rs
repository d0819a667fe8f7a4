//! Helpers shared by the integration tests: the reference directory and tensor comparison.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use drivestack_model::weights::{read_i64, read_safetensors};
use drivestack_model::{HostTensor, ModelInputs};

/// The `qwen3vl-tiny` reference directory (a copy of the shared reference, kept in the crate so that tests need
/// nothing outside the repository).
pub fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/reference/qwen3vl-tiny")
}

/// Every float tensor of `reference.safetensors` (integers widened to f32).
pub fn reference() -> BTreeMap<String, HostTensor> {
    read_safetensors(&reference_dir().join("reference.safetensors")).expect("reference.safetensors")
}

/// An integer tensor of `reference.safetensors`.
pub fn reference_ints(name: &str) -> (Vec<usize>, Vec<i64>) {
    read_i64(&reference_dir().join("reference.safetensors"), name).expect("read").expect(name)
}

/// The reference prompt with its image.
pub fn reference_inputs(r: &BTreeMap<String, HostTensor>) -> ModelInputs {
    let (_, ids) = reference_ints("input_ids");
    let (_, grid) = reference_ints("image_grid_thw");
    let (_, types) = reference_ints("mm_token_type_ids");
    ModelInputs {
        input_ids: vec![ids.iter().map(|&x| x as u32).collect()],
        attention_mask: None,
        mm_token_type_ids: Some(vec![types.iter().map(|&x| x as u8).collect()]),
        pixel_values: Some(r["pixel_values"].clone()),
        image_grid_thw: vec![[grid[0] as usize, grid[1] as usize, grid[2] as usize]],
    }
}

/// Max |a - b| after checking the element counts agree.
pub fn max_abs_diff(name: &str, got: &HostTensor, want: &HostTensor) -> f32 {
    assert_eq!(got.data.len(), want.data.len(), "{name}: got shape {:?}, reference shape {:?}", got.shape, want.shape);
    got.data.iter().zip(&want.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
}

/// Max |x|.
pub fn max_abs(t: &HostTensor) -> f32 {
    t.data.iter().map(|x| x.abs()).fold(0.0, f32::max)
}

/// Asserts `got` is within `rel * max(1, max|want|)` of `want`; returns the max error.
pub fn assert_close(name: &str, got: &HostTensor, want: &HostTensor, rel: f32) -> f32 {
    let err = max_abs_diff(name, got, want);
    let tol = rel * max_abs(want).max(1.0);
    assert!(err <= tol, "{name}: max abs diff {err:e} > tolerance {tol:e}");
    err
}
