//! The on-disk codebook: round trip, determinism, and clear errors for corrupt or mismatched files.

use drivestack_scene::{Pose2, Trajectory};
use drivestack_tokenizer::error::CodebookError;
use drivestack_tokenizer::storage::{load, save, METADATA_FILE, TENSORS_FILE};
use drivestack_tokenizer::{fit, FitConfig, StoredCodebook, Vocabulary};
use std::fs;
use std::path::Path;

fn trajectories() -> Vec<Trajectory> {
    (0..120)
        .map(|i| {
            let v = 0.5 + (i % 15) as f64;
            let w = ((i % 9) as f64 - 4.0) * 0.05;
            let mut pose = Pose2::IDENTITY;
            let poses = (0..8)
                .map(|_| {
                    pose = pose.compose(Pose2::new(0.5 * v, 0.0, 0.5 * w));
                    pose
                })
                .collect();
            Trajectory::new(poses, 0.5)
        })
        .collect()
}

fn stored() -> StoredCodebook {
    let cfg = FitConfig { scales: 16, codes: 24, iterations: 5, ..FitConfig::default() };
    let (codebook, _) = fit(&trajectories(), &cfg).expect("fit");
    let vocabulary = Vocabulary { base: 1000, end_id: 5, scales: 16, codes: codebook.num_codes() as u32 };
    StoredCodebook { codebook, vocabulary, fit: None }
}

fn saved(dir: &Path) -> StoredCodebook {
    let s = stored();
    save(dir, &s).expect("save");
    s
}

#[test]
fn round_trip_is_exact_and_bytes_are_deterministic() {
    let a = tempfile::tempdir().expect("tempdir");
    let b = tempfile::tempdir().expect("tempdir");
    let s = saved(a.path());
    saved(b.path());
    assert_eq!(load(a.path()).expect("load"), s);
    for f in [METADATA_FILE, TENSORS_FILE] {
        assert_eq!(fs::read(a.path().join(f)).expect("read"), fs::read(b.path().join(f)).expect("read"), "{f}");
    }
    // No temporary files are left behind.
    let names: Vec<String> =
        fs::read_dir(a.path()).expect("dir").map(|e| e.expect("entry").file_name().to_string_lossy().into()).collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn missing_files_are_named() {
    let d = tempfile::tempdir().expect("tempdir");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(&e, CodebookError::Missing { path } if path.ends_with(METADATA_FILE)), "{e}");
    saved(d.path());
    fs::remove_file(d.path().join(TENSORS_FILE)).expect("rm");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(&e, CodebookError::Missing { path } if path.ends_with(TENSORS_FILE)), "{e}");
}

#[test]
fn truncated_or_garbled_tensors_are_refused() {
    let d = tempfile::tempdir().expect("tempdir");
    saved(d.path());
    let p = d.path().join(TENSORS_FILE);
    let bytes = fs::read(&p).expect("read");
    fs::write(&p, &bytes[..bytes.len() - 9]).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Safetensors { .. }), "{e}");
    assert!(e.to_string().contains(TENSORS_FILE), "{e}");
    fs::write(&p, b"not a safetensors file").expect("write");
    assert!(matches!(load(d.path()).unwrap_err(), CodebookError::Safetensors { .. }));
}

#[test]
fn a_changed_value_breaks_the_checksum() {
    let d = tempfile::tempdir().expect("tempdir");
    saved(d.path());
    let p = d.path().join(TENSORS_FILE);
    let mut bytes = fs::read(&p).expect("read");
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01; // the lowest mantissa bit of the last shape number
    fs::write(&p, &bytes).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Mismatch { .. }), "{e}");
    assert!(e.to_string().contains("SHA-256"), "{e}");
}

#[test]
fn tensors_of_another_codebook_are_a_mismatch() {
    let a = tempfile::tempdir().expect("tempdir");
    let b = tempfile::tempdir().expect("tempdir");
    saved(a.path());
    let mut other = stored();
    let cfg = FitConfig { scales: 12, codes: 24, iterations: 5, ..FitConfig::default() };
    other.codebook = fit(&trajectories(), &cfg).expect("fit").0;
    other.vocabulary.scales = 12;
    other.vocabulary.codes = other.codebook.num_codes() as u32;
    save(b.path(), &other).expect("save");
    fs::copy(b.path().join(TENSORS_FILE), a.path().join(TENSORS_FILE)).expect("copy");
    let e = load(a.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Mismatch { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("\"scales\"") && msg.contains("[12]") && msg.contains("[16]"), "{msg}");
}

#[test]
fn metadata_problems_say_what_is_wrong() {
    let d = tempfile::tempdir().expect("tempdir");
    saved(d.path());
    let p = d.path().join(METADATA_FILE);
    let original = fs::read_to_string(&p).expect("read");

    fs::write(&p, original.replace("\"format_version\": 1", "\"format_version\": 2")).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Format { version: 2, .. }), "{e}");

    fs::write(&p, &original[..original.len() / 2]).expect("write");
    assert!(matches!(load(d.path()).unwrap_err(), CodebookError::Json { .. }));

    fs::write(&p, original.replace("\"segments\": 4", "\"segments\": 5")).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Json { .. }) && e.to_string().contains("segments"), "{e}");

    fs::write(&p, original.replace("\"num_scales\": 16", "\"num_scales\": 15")).expect("write");
    assert!(matches!(load(d.path()).unwrap_err(), CodebookError::Json { .. }));

    let v = serde_json::from_str::<serde_json::Value>(&original).expect("json");
    let mut v2 = v.clone();
    v2["vocabulary"]["scales"] = 15.into();
    v2["num_scales"] = 15.into();
    fs::write(&p, v2.to_string()).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Mismatch { .. }), "{e}");

    let mut v3 = v;
    v3["extra"] = 1.into();
    fs::write(&p, v3.to_string()).expect("write");
    let e = load(d.path()).unwrap_err();
    assert!(matches!(e, CodebookError::Json { .. }) && e.to_string().contains("extra"), "{e}");
}

#[test]
fn save_refuses_a_vocabulary_of_another_size() {
    let d = tempfile::tempdir().expect("tempdir");
    let mut s = stored();
    s.vocabulary.codes += 1;
    assert!(matches!(save(d.path(), &s).unwrap_err(), CodebookError::Invalid(_)));
    assert!(!d.path().join(METADATA_FILE).exists());
}
