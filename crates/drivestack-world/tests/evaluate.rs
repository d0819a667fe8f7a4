//! The scorer's many-scene evaluation (`drivestack_pdm::evaluate`) on a synthetic log (the scorer crate cannot
//! depend on the world, so this test lives here): rows follow the scenes, EC pairs consecutive scenes, a planner
//! that fails on one scene costs that scene only, and the summary and CSV agree with the rows.

use drivestack_pdm::evaluate::{evaluate, BaselinePlanner, ScenePlanner, SceneSet};
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::{Map, Scene};
use drivestack_world::{generate::generate_map, generate_log, WorldConfig};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

fn set(seed: u64) -> SceneSet {
    let cfg = WorldConfig::default();
    let gm = generate_map(&cfg, seed, 0).expect("map");
    let log = generate_log(&cfg, seed, 0).expect("log");
    let map = Map::new(gm.layers);
    let maps = BTreeMap::from([(map.layers.name.clone(), map)]);
    SceneSet { scenes: log.scenes, maps }
}

/// Plans like the expert, except on one scene, where it fails.
struct FailsOn(String);

impl ScenePlanner for FailsOn {
    fn name(&self) -> String {
        "fails-on-one".into()
    }
    fn plan(&self, scene: &Scene, cache: &MetricCache) -> Result<Vec<[f64; 3]>, String> {
        if scene.token == self.0 {
            Err("no plan here".into())
        } else {
            Ok(cache.trajectory.clone())
        }
    }
}

#[test]
fn evaluation_rows_summary_and_csv_agree() {
    let set = set(4);
    let n = set.scenes.len();
    assert!(n >= 5, "{n} scenes");
    let failing = FailsOn(set.scenes[2].token.clone());
    let calls = AtomicUsize::new(0);
    let planners: [&dyn ScenePlanner; 3] = [&BaselinePlanner::Expert, &BaselinePlanner::ConstantVelocity, &failing];
    let opts = V2Options::default();
    let scores = evaluate(&set, &planners, opts, &|| {
        calls.fetch_add(1, Ordering::Relaxed);
    });
    assert_eq!(calls.load(Ordering::Relaxed), n * 4, "one progress step per cache and per scored row");
    assert_eq!(scores.len(), 3);
    for s in &scores {
        assert_eq!(s.rows.len(), n);
        for (r, scene) in s.rows.iter().zip(&set.scenes) {
            assert_eq!(r.token, scene.token);
        }
    }
    let (expert, cv, fail) = (&scores[0], &scores[1], &scores[2]);
    assert_eq!(expert.planner, "expert");

    // Each expert row equals a direct score of its cache, with the previous scene's cache as EC's `prev`.
    let map = set.maps.values().next().expect("one map");
    let caches: Vec<MetricCache> = set.scenes.iter().map(|s| MetricCache::from_scene(s, map).expect("cache")).collect();
    for (i, row) in expert.rows.iter().enumerate() {
        let mut c = caches[i].clone();
        let has_prev =
            i > 0 && set.scenes[i].frames[set.scenes[i].current_index() - 1].token == set.scenes[i - 1].token;
        if has_prev {
            c.prev = Some(Box::new(caches[i - 1].clone()));
        }
        let direct = PreparedCache::new(&c).expect("prepared").score_v2(&c.trajectory, opts).expect("score");
        let v2 = row.v2.as_ref().expect("expert scored");
        assert_eq!(v2.epdms, direct.epdms, "scene {i}");
        assert_eq!(v2.ec.is_some(), has_prev, "scene {i}: EC only with a previous frame");
        assert!(row.pdms_v1.is_some(), "10 future frames give the v1 horizon");
    }
    // Consecutive scenes of one log: every scene but the first has its previous frame in the set.
    assert_eq!(expert.summary().scored_ec, n - 1);

    // The failing planner loses exactly its one scene; its other rows equal the expert's.
    assert!(fail.rows[2].error.as_deref().is_some_and(|e| e.contains("no plan here")), "{:?}", fail.rows[2].error);
    assert!(fail.rows[2].v2.is_none());
    let fs = fail.summary();
    assert_eq!((fs.scenes, fs.scored), (n, n - 1));
    for i in (0..n).filter(|&i| i != 2 && i != 3) {
        assert_eq!(fail.rows[i].v2.as_ref().map(|v| v.epdms), expert.rows[i].v2.as_ref().map(|v| v.epdms));
    }
    // Scene 3's previous frame (scene 2) has no plan: it is scored without EC.
    assert!(fail.rows[3].v2.as_ref().expect("scored").ec.is_none());

    // The summary is the mean of the rows.
    let es = expert.summary();
    let mean_epdms = expert.rows.iter().map(|r| r.v2.as_ref().map_or(0.0, |v| v.epdms)).sum::<f64>() / n as f64;
    assert!((es.means.score - mean_epdms).abs() < 1e-12);
    let mean_ec = expert.rows.iter().filter_map(|r| r.v2.as_ref()?.ec).sum::<f64>() / (n - 1) as f64;
    assert!((es.means.ec - mean_ec).abs() < 1e-12);
    assert!(es.means.score > cv.summary().means.score, "the expert beats constant velocity");

    // CSV: a header and one line per scene, navsim's columns, the failed scene invalid with empty cells.
    let csv = fail.to_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), n + 1);
    assert!(lines[0].starts_with("token,valid,no_at_fault_collisions,"));
    assert!(lines[0].ends_with(",two_frame_extended_comfort,score"));
    let cols = lines[0].split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == cols));
    assert_eq!(lines[3], format!("{},False{}", set.scenes[2].token, ",".repeat(cols - 2)));
    assert!(lines[1].starts_with(&format!("{},True,", set.scenes[0].token)));
}
