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

#[test]
fn import_cache_and_score() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("navsim");
    for d in ["maps", "navsim_logs", "sensor_blobs", "scene_filter"] {
        copy_dir(&fixtures().join(d), &root.join(d));
    }
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    let ds = tmp.path().join("dataset");
    let out = ok(&[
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
        &s(ds.clone()),
        "--json",
    ]);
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
