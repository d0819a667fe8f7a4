//! The scorer's many-scene evaluation (`drivestack_pdm::evaluate`) on a synthetic log (the scorer crate cannot
//! depend on the world, so this test lives here): rows follow the scenes, EC pairs consecutive scenes, a planner
//! that fails on one scene costs that scene only, and the summary and CSV agree with the rows.

use drivestack_pdm::evaluate::{evaluate, plan_scene, BaselinePlanner, PlanInput, ScenePlanner, SceneSet};
use drivestack_pdm::{MetricCache, PdmError, PreparedCache, V2Options};
use drivestack_scene::Map;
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

/// Plans like the expert, except on one scene, where it fails (`Err`) or, with `nan`, returns an unusable plan.
struct FailsOn {
    token: String,
    nan: bool,
}

impl ScenePlanner for FailsOn {
    fn name(&self) -> String {
        if self.nan { "nan-on-one" } else { "fails-on-one" }.into()
    }
    /// It plans like the expert, from the logged future.
    fn requires_scene(&self) -> bool {
        true
    }
    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        let expert = BaselinePlanner::Expert.plan(input)?;
        match (input.observation.token == self.token, self.nan) {
            (false, _) => Ok(expert),
            (true, false) => Err(PdmError::planner(self.name(), "no plan here")),
            (true, true) => {
                let mut t = expert;
                t[3][1] = f64::NAN;
                Ok(t)
            }
        }
    }
}

/// A planner that records whether it was handed the scene.
struct Peeks;

impl ScenePlanner for Peeks {
    fn name(&self) -> String {
        "peeks".into()
    }
    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        match input.scene {
            Some(_) => Err(PdmError::planner(self.name(), "handed the scene")),
            None => BaselinePlanner::ConstantVelocity.plan(input),
        }
    }
}

/// A planner that reads the logged future without requiring the scene: its error is the scorer's own.
struct Cheats;

impl ScenePlanner for Cheats {
    fn name(&self) -> String {
        "cheats".into()
    }
    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        Ok(input.full_scene()?.future_trajectory().poses.iter().map(|p| [p.x, p.y, p.heading]).collect())
    }
}

#[test]
fn evaluation_rows_summary_and_csv_agree() {
    let set = set(4);
    let n = set.scenes.len();
    assert!(n >= 5, "{n} scenes");
    let failing = FailsOn { token: set.scenes[2].token.clone(), nan: false };
    let nan = FailsOn { token: set.scenes[2].token.clone(), nan: true };
    let calls = AtomicUsize::new(0);
    let planners: [&dyn ScenePlanner; 4] =
        [&BaselinePlanner::Expert, &BaselinePlanner::ConstantVelocity, &failing, &nan];
    let opts = V2Options::default();
    let scores = evaluate(&set, &planners, opts, &|| {
        calls.fetch_add(1, Ordering::Relaxed);
    });
    assert_eq!(calls.load(Ordering::Relaxed), n * 5, "one progress step per cache and per scored row");
    assert_eq!(scores.len(), 4);
    for s in &scores {
        assert_eq!(s.rows.len(), n);
        for (r, scene) in s.rows.iter().zip(&set.scenes) {
            assert_eq!(r.token, scene.token);
        }
    }
    let (expert, cv, fail, nan_rows) = (&scores[0], &scores[1], &scores[2], &scores[3]);
    assert_eq!(expert.planner, "expert");

    // Each expert and constant-velocity row equals a direct score of its cache with the planner's plan, with the
    // previous scene's cache carrying the same planner's previous plan as EC's `prev` (EPDMS and PDMS v1).
    let map = set.maps.values().next().expect("one map");
    let caches: Vec<MetricCache> = set.scenes.iter().map(|s| MetricCache::from_scene(s, map).expect("cache")).collect();
    for (planner, rows) in [(BaselinePlanner::Expert, expert), (BaselinePlanner::ConstantVelocity, cv)] {
        let csv_v1 = rows.to_csv_v1();
        let plans: Vec<Vec<[f64; 3]>> =
            set.scenes.iter().map(|s| plan_scene(&planner, s, map).expect("plan")).collect();
        if planner == BaselinePlanner::Expert {
            assert!(plans.iter().zip(&caches).all(|(p, c)| *p == c.trajectory), "the expert plans the logged future");
        }
        for (i, row) in rows.rows.iter().enumerate() {
            let mut c = MetricCache { trajectory: plans[i].clone(), ..caches[i].clone() };
            let has_prev =
                i > 0 && set.scenes[i].frames[set.scenes[i].current_index() - 1].token == set.scenes[i - 1].token;
            if has_prev {
                c.prev = Some(Box::new(MetricCache { trajectory: plans[i - 1].clone(), ..caches[i - 1].clone() }));
            }
            let prepared = PreparedCache::new(&c).expect("prepared");
            let direct = prepared.score_v2(&plans[i], opts).expect("score");
            let v2 = row.v2.as_ref().expect("scored");
            assert_eq!(row.trajectory, plans[i], "{planner:?} scene {i}");
            assert_eq!(v2.epdms, direct.epdms, "{planner:?} scene {i}");
            assert_eq!(v2.ec, direct.ec, "{planner:?} scene {i}");
            assert_eq!(v2.ec.is_some(), has_prev, "scene {i}: EC only with a previous frame");
            let v1 = prepared.score_v1(&plans[i]).expect("10 future frames give the v1 horizon");
            assert_eq!(row.pdms_v1(), Some(v1.pdms), "{planner:?} scene {i}");
            let cells = [v1.nc, v1.dac, v1.ep, v1.ttc, v1.c, v1.ddc, v1.pdms].map(|x| x.to_string()).join(",");
            let line = format!("{},True,{cells}", row.token);
            assert!(csv_v1.lines().any(|l| l == line), "{planner:?} scene {i}: v1 CSV row {line}");
        }
    }
    // Consecutive scenes of one log: every scene but the first has its previous frame in the set.
    assert_eq!(expert.summary().scored_ec, n - 1);

    // The failing planner loses exactly its one scene; its other rows equal the expert's.
    let e = fail.rows[2].error.as_deref().unwrap_or_default();
    assert_eq!(e, "planner fails-on-one: no plan here");
    assert!(fail.rows[2].v2.is_none());
    let fs = fail.summary();
    assert_eq!((fs.scenes, fs.scored), (n, n - 1));
    for i in (0..n).filter(|&i| i != 2 && i != 3) {
        assert_eq!(fail.rows[i].v2.as_ref().map(|v| v.epdms), expert.rows[i].v2.as_ref().map(|v| v.epdms));
    }
    // Scene 3's previous frame (scene 2) has no plan: it is scored without EC.
    assert!(fail.rows[3].v2.as_ref().expect("scored").ec.is_none());

    // An unusable plan (NaN) is an error of its own scene only: the next scene is scored, without EC.
    let e = nan_rows.rows[2].error.as_deref().unwrap_or_default();
    assert!(e.contains("trajectory[3]") && nan_rows.rows[2].v2.is_none(), "{e:?}");
    assert!(nan_rows.rows[3].v2.as_ref().expect("scored").ec.is_none());
    for i in (0..n).filter(|&i| i != 2 && i != 3) {
        assert_eq!(nan_rows.rows[i].v2.as_ref().map(|v| v.epdms), expert.rows[i].v2.as_ref().map(|v| v.epdms));
    }
    assert_eq!(nan_rows.rows[3].v2.as_ref().map(|v| v.epdms_no_ec), expert.rows[3].v2.as_ref().map(|v| v.epdms_no_ec));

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

/// PDM-Closed plans from the observation alone, and its plan is the metric cache's PDM-Closed reference sampled
/// at 0.5 … 4.0 s, relative to the ego; a planner that does not require the scene is never handed it.
#[test]
fn pdm_closed_from_the_observation_is_the_cache_reference() {
    for seed in [4, 7] {
        let set = set(seed);
        let map = set.maps.values().next().expect("one map");
        let mut compared = 0;
        for scene in set.scenes.iter().step_by(3) {
            let Ok(cache) = MetricCache::from_scene(scene, map) else { continue };
            let plan = plan_scene(&BaselinePlanner::PdmClosed, scene, map).expect("plan");
            let origin = drivestack_scene::Pose2::new(cache.ego.x, cache.ego.y, cache.ego.heading);
            assert_eq!(plan.len(), 8);
            for (k, p) in plan.iter().enumerate() {
                let t = 0.5 * (k + 1) as f64;
                let r = cache.pdm_reference_at(t).expect("reference state");
                let q = origin.relative(drivestack_scene::Pose2::new(r[1], r[2], r[3]));
                for (a, b) in p.iter().zip([q.x, q.y, q.heading]) {
                    assert!((a - b).abs() < 1e-9, "seed {seed} scene {} t {t}: {p:?} vs {q:?}", scene.token);
                }
            }
            // The future does not reach it: the same scene cut off after its current frame plans the same.
            let mut blind = scene.clone();
            blind.frames.truncate(scene.current_index() + 1);
            assert_eq!(plan_scene(&BaselinePlanner::PdmClosed, &blind, map).expect("plan"), plan);
            compared += 1;
        }
        assert!(compared >= 3, "seed {seed}: {compared} scenes compared");
    }
    let set = set(4);
    let rows = &evaluate(&set, &[&Peeks], V2Options::default(), &|| ())[0].rows;
    assert!(rows.iter().all(|r| r.error.is_none()), "{:?}", rows.iter().find_map(|r| r.error.clone()));
    // A planner that is not handed the scene cannot read it: every row says so, naming the planner.
    let rows = &evaluate(&set, &[&Cheats], V2Options::default(), &|| ())[0].rows;
    let want = "planner cheats: this planner reads the whole scene, but requires_scene() is false";
    assert!(rows.iter().all(|r| r.v2.is_none() && r.error.as_deref() == Some(want)), "{:?}", rows[0].error);
}
