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
    let (s, failures) = cache_dataset(&ds_dir, &cache_dir, &|| {
        ticks.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(failures.is_empty(), "{failures:?}");
    assert_eq!((s.built, s.skipped, s.failed), (25, 0, 0));
    assert_eq!(ticks.load(Ordering::Relaxed), 25);
    eprintln!("metric caching: {:.1} scenes/s", 25.0 / secs);
    // The caches from the dataset equal the official ones where the scorer looks (PDM reference, agents).
    for token in ["b1854598bcf578ca", "eed55198533bd839", "30c9f5f320631896"] {
        let ours = MetricCache::read(cache_dir.join(format!("{token}.json"))).unwrap();
        let exp = MetricCache::read(fixtures().join(format!("expected/metric_cache/{token}.json"))).unwrap();
        assert_eq!(ours.route_lane_ids, exp.route_lane_ids);
        assert_eq!(ours.agents.len(), exp.agents.len());
        for (p, q) in ours.pdm_reference.iter().zip(&exp.pdm_reference) {
            for i in 0..4 {
                assert!((p[i] - q[i]).abs() < 1e-6, "{token}: {p:?} vs {q:?}");
            }
        }
    }
    // Unchanged inputs: everything skipped. A removed cache file: only that one rebuilt.
    let (s, _) = cache_dataset(&ds_dir, &cache_dir, &|| {}).unwrap();
    assert_eq!((s.built, s.skipped), (0, 25));
    std::fs::remove_file(cache_dir.join("b1854598bcf578ca.json")).unwrap();
    std::fs::write(cache_dir.join("eed55198533bd839.inputs"), "stale\n").unwrap();
    let (s, _) = cache_dataset(&ds_dir, &cache_dir, &|| {}).unwrap();
    assert_eq!((s.built, s.skipped), (2, 23));
}
