//! End-to-end tests of the command line: generate → check → stats → render, determinism, and errors that
//! name files and fields.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
mod common;
use common::{drivestack, ok};

/// Every file under `dir` with its bytes, keyed by relative path.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn generate(dir: &Path, logs: usize, seed: u64) {
    ok(&[
        "generate",
        "--out",
        dir.to_str().unwrap(),
        "--logs",
        &logs.to_string(),
        "--seed",
        &seed.to_string(),
        "--images",
        "none",
    ]);
}

#[test]
fn generate_check_stats_render_and_determinism() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let c = tmp.path().join("c");
    generate(&a, 3, 7);
    generate(&b, 3, 7);
    generate(&c, 3, 8);

    let check = ok(&["dataset", "check", a.to_str().unwrap()]);
    assert!(check.starts_with("ok:") && check.contains(" 0 problems"), "{check}");

    let ta = tree(&a);
    assert!(ta.keys().any(|k| k.starts_with("maps")), "maps stored");
    assert!(ta.len() > 10, "scenes written: {}", ta.len());
    assert_eq!(ta, tree(&b), "same seed, byte-identical dataset");
    assert_ne!(ta, tree(&c), "another seed, another dataset");

    let stats: serde_json::Value =
        serde_json::from_str(&ok(&["dataset", "stats", a.to_str().unwrap(), "--json"])).expect("stats JSON");
    let scenes = stats["scenes"].as_u64().expect("scene count");
    assert!(scenes > 10, "{stats}");

    // Render the first scene listed in the manifest.
    let manifest: serde_json::Value = serde_json::from_slice(&ta[Path::new("manifest.json")]).unwrap();
    let first_log = manifest["logs"].as_object().and_then(|l| l.values().next()).expect("a log").clone();
    let token = first_log["scenes"][0].as_str().expect("a scene token").to_string();
    let png = tmp.path().join("scene.png");
    ok(&["render", "bev", "--dataset", a.to_str().unwrap(), "--scene", &token, "--out", png.to_str().unwrap()]);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

    // An unknown scene token is a clear error, not a panic.
    let out = drivestack(&["render", "bev", "--dataset", a.to_str().unwrap(), "--scene", "nope", "--out", "x.png"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope"));
}

#[test]
fn check_reports_a_broken_scene_file_by_name_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("d");
    generate(&d, 1, 3);
    // Remove a required field from one scene file.
    let scene_file = tree(&d).into_keys().find(|k| k.starts_with("scenes")).expect("a scene file");
    let path = d.join(&scene_file);
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    v["scene"]["frames"][0].as_object_mut().unwrap().remove("ego");
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();

    let out = drivestack(&["dataset", "check", d.to_str().unwrap()]);
    assert!(!out.status.success(), "a broken dataset fails the check");
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let name = scene_file.file_name().unwrap().to_str().unwrap();
    assert!(text.contains(name), "names the file: {text}");
    assert!(text.contains("ego"), "names the field: {text}");
}

#[test]
fn bad_arguments_and_configs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("world.toml");
    std::fs::write(&cfg, "no_such_setting = 3\n").unwrap();
    let out = drivestack(&[
        "generate",
        "--out",
        tmp.path().join("o").to_str().unwrap(),
        "--logs",
        "1",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("world.toml") && err.contains("no_such_setting"), "{err}");

    let out = drivestack(&["dataset", "check", tmp.path().join("missing").to_str().unwrap()]);
    assert!(!out.status.success());
}
