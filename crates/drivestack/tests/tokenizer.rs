//! End-to-end test of `drivestack tokenizer fit|eval`: deterministic codebook files, the eval JSON object, and
//! clear errors for a corrupt codebook.

use std::path::Path;
mod common;
use common::{drivestack, ok};

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn fit_is_deterministic_and_eval_reports_reconstruction_and_pdms() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let data = tmp.path().join("world");
    ok(&["generate", "--out", s(&data), "--logs", "3", "--seed", "5", "--images", "none"]);
    let (a, b) = (tmp.path().join("cb_a"), tmp.path().join("cb_b"));
    for out in [&a, &b] {
        ok(&["tokenizer", "fit", "--dataset", s(&data), "--out", s(out), "--scales", "16", "--codes", "32"]);
    }
    for f in ["codebook.json", "codebook.safetensors"] {
        let (x, y) = (std::fs::read(a.join(f)).expect("read"), std::fs::read(b.join(f)).expect("read"));
        assert_eq!(x, y, "{f} is byte-identical for the same seed");
    }
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("codebook.json")).expect("read")).expect("JSON");
    assert_eq!(meta["format_version"], 1);
    assert_eq!(meta["num_scales"], 16);
    assert_eq!(meta["vocabulary"]["base"], 151_669);

    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "tokenizer",
        "eval",
        "--codebook",
        s(&a),
        "--dataset",
        s(&data),
        "--split",
        "train",
        "--json",
    ]))
    .expect("one JSON object");
    let scenes = v["scenes"].as_u64().expect("scenes");
    assert!(scenes > 10, "{v}");
    let (ade, fde) = (v["ade"].as_f64().expect("ade"), v["fde"].as_f64().expect("fde"));
    assert!(ade > 0.0 && ade < 0.3 && fde >= ade * 0.5 && fde < 0.6, "{v}");
    let (pe, pr) = (v["pdms_expert"].as_f64().expect("scored"), v["pdms_reconstructed"].as_f64().expect("scored"));
    assert!((0.0..=1.0).contains(&pe) && (pe - pr).abs() < 0.05, "{v}");
    assert_eq!(v["pdms_scenes"].as_u64(), Some(scenes), "{v}");
    // The human-readable form adds the sub-score table of both, whose EPDMS column is the JSON's means.
    let text = ok(&["tokenizer", "eval", "--codebook", s(&a), "--dataset", s(&data), "--split", "train"]);
    let row = |name: &str| -> Vec<f64> {
        let line = text.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("no `{name}` row: {text}"));
        line[name.len()..].split_whitespace().map(|x| x.parse().expect("a number")).collect()
    };
    for (name, mean) in [("expert ", pe), ("reconstructed ", pr)] {
        let cells = row(name);
        assert_eq!(cells.len(), 11, "{text}");
        assert!((cells[9] - 100.0 * mean).abs() < 0.051, "{name}: {cells:?} vs {mean}");
    }

    // A corrupt tensor file is a clear error naming the file.
    std::fs::write(a.join("codebook.safetensors"), b"garbage").expect("write");
    let out = drivestack(&["tokenizer", "eval", "--codebook", s(&a), "--dataset", s(&data), "--no-pdms"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("codebook.safetensors") && err.contains("safetensors"), "{err}");
}
