//! `drivestack navsim import|cache` on the fixture of real-format NAVSIM data (copied into a temporary
//! directory: nothing is written next to the fixture), then `drivestack score --cache` on a cache it wrote.

mod common;

use common::{drivestack, ok};
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../drivestack-navsim/tests/fixtures")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// Copies the fixture under `tmp` and imports it into `ds`; returns the import's JSON summary.
fn import_fixture(tmp: &Path, ds: &Path) -> String {
    let root = tmp.join("navsim");
    for d in ["maps", "navsim_logs", "sensor_blobs", "scene_filter"] {
        copy_dir(&fixtures().join(d), &root.join(d));
    }
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    ok(&[
        "navsim",
        "import",
        "--logs",
        &s(root.join("navsim_logs/test")),
        "--maps",
        &s(root.join("maps")),
        "--sensors",
        &s(root.join("sensor_blobs/test")),
        "--filter",
        &s(root.join("scene_filter/navsim_fixture.yaml")),
        "--out",
        &s(ds.to_path_buf()),
        "--json",
    ])
}

#[test]
fn import_cache_and_score() {
    let tmp = tempfile::tempdir().unwrap();
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    let ds = tmp.path().join("dataset");
    let out = import_fixture(tmp.path(), &ds);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["scenes"], 25);
    ok(&["dataset", "check", &s(ds.clone())]);

    let cache = tmp.path().join("cache");
    let out = ok(&["navsim", "cache", "--dataset", &s(ds.clone()), "--out", &s(cache.clone()), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((v["built"].as_u64(), v["skipped"].as_u64()), (Some(25), Some(0)), "{v}");
    eprintln!("cache throughput: {} scenes/s", v["scenes_per_second"]);
    let out = ok(&["navsim", "cache", "--dataset", &s(ds.clone()), "--out", &s(cache.clone()), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((v["built"].as_u64(), v["skipped"].as_u64()), (Some(0), Some(25)), "{v}");

    // The scorer reads the cache: the human trajectory of the first token scores EPDMS 1 (README table).
    let out = ok(&["score", "--cache", &s(cache.join("b1854598bcf578ca.json")), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["score"].as_f64(), Some(1.0), "{out}");
    // Token 398366f2d9addea6: the human plan fails history comfort (HC 0) in navsim.
    let out = ok(&["score", "--cache", &s(cache.join("398366f2d9addea6.json")), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((v["hc"].as_f64(), v["nc"].as_f64()), (Some(0.0), Some(1.0)), "{out}");
}

#[test]
fn missing_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = drivestack(&[
        "navsim",
        "import",
        "--logs",
        tmp.path().join("nope").to_str().unwrap(),
        "--maps",
        tmp.path().to_str().unwrap(),
        "--out",
        tmp.path().join("ds").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope"), "{err}");
}

/// Real data through the training room unchanged: the imported fixture trains a `tiny` stage-1 run (on its one
/// log, so on split `test`) and `eval` writes the per-token CSV in navsim's columns.
#[cfg(feature = "model")]
#[test]
fn a_stage1_run_trains_and_evaluates_on_imported_navsim_data() {
    let tmp = tempfile::tempdir().unwrap();
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    let ds = s(tmp.path().join("dataset"));
    import_fixture(tmp.path(), Path::new(&ds));
    let run = s(tmp.path().join("run"));
    let sft = ["train", "sft", "--dataset", &ds, "--out", &run, "--preset", "tiny", "--split", "test"];
    let out = ok(&[&sft[..], &["--val-split", "test", "--steps", "2", "--workers", "1"]].concat());
    assert!(out.contains("trained 2 steps"), "{out}");
    let ev = tmp.path().join("ev");
    let stdout =
        ok(&["eval", "--checkpoint", &run, "--dataset", &ds, "--split", "test", "--json", "--out", &s(ev.clone())]);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(v["scenes"], 25, "{v}");
    assert!((0.0..=1.0).contains(&v["epdms"].as_f64().expect("an EPDMS")), "{v}");
    let csv = std::fs::read_to_string(ev.join("eval.csv")).expect("eval.csv");
    let header = csv.lines().next().expect("a header");
    assert!(header.starts_with("token,valid,no_at_fault_collisions,drivable_area_compliance"), "{header}");
    assert!(header.ends_with(",score"), "{header}");
    assert_eq!(csv.lines().count(), 1 + 25, "one row per token");
    assert!(csv.contains("b1854598bcf578ca,"), "the fixture's first token has its row");
    // No train split to fit ego-knn on: the table has the other baselines and not it.
    let table = std::fs::read_to_string(ev.join("eval.txt")).expect("eval.txt");
    assert!(table.contains("pdm-closed") && table.contains("expert") && !table.contains("ego-knn"), "{table}");
    // Stage 3 on the same split, and `plan` on one of its tokens.
    let critic = s(tmp.path().join("critic"));
    let stage3 = ["train", "critic", "--actor", &run, "--dataset", &ds, "--out", &critic, "--split", "test"];
    ok(&[&stage3[..], &["--steps", "2", "--stride", "2", "--min-gap", "0"]].concat());
    let pl = ok(&["plan", "--checkpoint", &critic, "--dataset", &ds, "--scene", "b1854598bcf578ca", "--json"]);
    let p: serde_json::Value = serde_json::from_str(pl.trim()).unwrap_or_else(|e| panic!("{e}: {pl}"));
    assert!(!p["candidates"].as_array().expect("candidates").is_empty(), "{p}");
    assert!((0.0..=1.0).contains(&p["plan"]["epdms"].as_f64().expect("an EPDMS")), "{p}");
}
