//! Shared helpers of the integration tests: the reference scenarios and official outputs (a copy of the
//! project's PDM reference data, `tests/reference/`).
#![allow(dead_code)]

use serde_json::Value;
use std::path::PathBuf;

pub fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests").join("reference")
}

/// Names of the 14 reference scenarios.
pub fn scenario_names() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(reference_dir().join("scenarios"))
        .expect("tests/reference/scenarios exists")
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix(".json")).map(String::from))
        .collect();
    v.sort();
    assert_eq!(v.len(), 14, "the reference set has 14 scenarios");
    v
}

pub fn scenario_path(name: &str) -> PathBuf {
    reference_dir().join("scenarios").join(format!("{name}.json"))
}

pub fn expected(name: &str) -> Value {
    let p = reference_dir().join("expected").join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&p).expect("expected file")).expect("expected json")
}

pub fn states(v: &Value) -> Vec<[f64; 11]> {
    v.as_array()
        .expect("state list")
        .iter()
        .map(|r| {
            let mut s = [0.0; 11];
            for (i, x) in r.as_array().expect("row").iter().enumerate() {
                s[i] = x.as_f64().expect("number");
            }
            s
        })
        .collect()
}

/// Max |a − b| over the given columns; panics on a row-count mismatch.
pub fn max_diff(a: &[[f64; 11]], b: &[[f64; 11]], cols: &[usize]) -> f64 {
    assert_eq!(a.len(), b.len(), "row count");
    let mut m: f64 = 0.0;
    for (ra, rb) in a.iter().zip(b) {
        for &c in cols {
            m = m.max((ra[c] - rb[c]).abs());
        }
    }
    m
}
