//! Import into a DriveStack dataset (in a temporary directory), then incremental metric caching of it.

use drivestack_navsim::cache::cache_dataset;
use drivestack_navsim::import::{import_dataset, ImportOptions};
use drivestack_navsim::scene::SceneFilter;
use drivestack_pdm::MetricCache;
use drivestack_scene::dataset::{check, Dataset};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

#[test]
fn import_then_cache_incrementally() {
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = tmp.path().join("dataset");
    let opts = ImportOptions {
        logs: fixtures().join("navsim_logs/test"),
        maps: fixtures().join("maps"),
        sensors: Some(fixtures().join("sensor_blobs/test")),
        filter: SceneFilter::read_yaml(fixtures().join("scene_filter/navsim_fixture.yaml")).unwrap(),
        split: None,
    };
    let manifest = import_dataset(&opts, &ds_dir, false).unwrap();
    assert_eq!(manifest.counts.scenes, 25);
    let report = check(&ds_dir);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    let ds = Dataset::open(&ds_dir).unwrap();
    let scene = ds.scene("b1854598bcf578ca").unwrap();
    assert_eq!(scene.frames.len(), 14);
    assert_eq!(scene.cameras.len(), 8);
    assert_eq!((scene.cameras[0].width, scene.cameras[0].height), (64, 36));
    assert_eq!(scene.frames[3].images.len(), 8);

    let cache_dir = tmp.path().join("cache");
    let ticks = AtomicUsize::new(0);
    let t = std::time::Instant::now();
    let s = cache_dataset(&ds_dir, &cache_dir, &|| {
        ticks.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(s.failures.is_empty(), "{:?}", s.failures);
    assert_eq!((s.built, s.skipped, s.failed()), (25, 0, 0));
    assert_eq!(ticks.load(Ordering::Relaxed), 25);
    eprintln!("metric caching: {:.1} scenes/s", 25.0 / secs);
    // The caches from the dataset equal the official ones where the scorer looks (PDM reference, agents).
    for token in ["b1854598bcf578ca", "eed55198533bd839", "30c9f5f320631896"] {
        let ours = MetricCache::read(cache_dir.join(format!("{token}.json"))).unwrap();
        let exp = MetricCache::read(fixtures().join(format!("expected/metric_cache/{token}.json"))).unwrap();
        assert_eq!(ours.route_lane_ids, exp.route_lane_ids);
        assert_eq!(ours.agents.len(), exp.agents.len());
        assert_eq!(ours.pdm_reference.len(), exp.pdm_reference.len(), "{token}");
        for (p, q) in ours.pdm_reference.iter().zip(&exp.pdm_reference) {
            for i in 0..4 {
                assert!((p[i] - q[i]).abs() < 1e-6, "{token}: {p:?} vs {q:?}");
            }
        }
    }
    // Unchanged inputs: everything skipped. A removed cache file: only that one rebuilt.
    let s = cache_dataset(&ds_dir, &cache_dir, &|| {}).unwrap();
    assert_eq!((s.built, s.skipped), (0, 25));
    std::fs::remove_file(cache_dir.join("b1854598bcf578ca.json")).unwrap();
    std::fs::write(cache_dir.join("eed55198533bd839.inputs"), "stale\n").unwrap();
    let s = cache_dataset(&ds_dir, &cache_dir, &|| {}).unwrap();
    assert_eq!((s.built, s.skipped), (2, 23));
}

/// A filter that selects nothing fails before the output is touched: an existing dataset survives, with
/// `overwrite` too, byte for byte.
#[test]
fn empty_selection_leaves_an_existing_dataset_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = tmp.path().join("dataset");
    let mut opts = ImportOptions {
        logs: fixtures().join("navsim_logs/test"),
        maps: fixtures().join("maps"),
        sensors: None,
        filter: SceneFilter { tokens: Some(vec!["b1854598bcf578ca".into()]), ..SceneFilter::navtest() },
        split: None,
    };
    let manifest = import_dataset(&opts, &ds_dir, false).unwrap();
    assert_eq!(manifest.counts.scenes, 1);
    let snapshot = |dir: &std::path::Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut out = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.push((p.clone(), std::fs::read(&p).unwrap()));
                }
            }
        }
        out.sort();
        out
    };
    let before = snapshot(&ds_dir);
    assert!(before.iter().any(|(p, _)| p.ends_with("manifest.json")));
    for tokens in [Vec::new(), vec!["no-such-token".to_string()]] {
        opts.filter.tokens = Some(tokens);
        for overwrite in [true, false] {
            let err = import_dataset(&opts, &ds_dir, overwrite).unwrap_err();
            assert!(err.to_string().contains("selects no scene"), "{err}");
            assert_eq!(snapshot(&ds_dir), before);
        }
    }
    // The output directory is not created either.
    let fresh = tmp.path().join("fresh");
    assert!(import_dataset(&opts, &fresh, true).is_err());
    assert!(!fresh.exists());
    assert_eq!(Dataset::open(&ds_dir).unwrap().len(None), 1);
}
