//! Scoring the human, constant-velocity and PDM-Closed plans from metric caches built from the fixture gives the
//! official scores (expected/scores/, expected/scores_summary.json).

use drivestack_navsim::cache::build_metric_cache;
use drivestack_navsim::map::load_map;
use drivestack_navsim::plans::{constant_velocity_plan, human_plan, pdm_closed_plan};
use drivestack_navsim::scene::{load_scenes, SceneFilter};
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::Map;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}
fn json(rel: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join(rel)).unwrap()).unwrap()
}

#[test]
fn plans_and_scores_equal_expected() {
    let filter = SceneFilter::read_yaml(fixtures().join("scene_filter/navsim_fixture.yaml")).unwrap();
    let scenes = load_scenes(&fixtures().join("navsim_logs/test"), &filter).unwrap();
    let map = Map::new(load_map(&fixtures().join("maps"), "us-ma-boston").unwrap());
    let caches: BTreeMap<String, MetricCache> = scenes
        .iter()
        .map(|s| (s.token().to_string(), build_metric_cache(&s.to_scene(&|_| None).unwrap(), &map).unwrap()))
        .collect();
    let summary = json("expected/scores_summary.json");
    let mut epdms_sum: BTreeMap<&str, f64> = BTreeMap::new();
    for s in &scenes {
        let token = s.token();
        let e_scene = json(&format!("expected/scenes/{token}.json"));
        let e_scores = json(&format!("expected/scores/{token}.json"));
        let cache = &caches[token];
        // A reference missing one of the 8 sample times is an error, not a shorter plan.
        let mut broken = cache.clone();
        broken.pdm_reference.retain(|r| (r[0] - 2.0).abs() > 1e-9);
        let err = pdm_closed_plan(&broken).unwrap_err().to_string();
        assert!(err.contains("t = 2 s"), "{err}");
        let plans = [
            ("human", human_plan(s)),
            ("constant_velocity", constant_velocity_plan(s)),
            ("pdm_closed", pdm_closed_plan(cache).unwrap()),
        ];
        // The previous token (0.5 s earlier) when it is scored too: two-frame extended comfort.
        let prev_token = s.frames[s.metadata.num_history_frames - 2].token.clone();
        for (name, plan) in &plans {
            let expected_plan: Vec<[f64; 3]> = e_scene["trajectories"][name]["poses"]
                .as_array()
                .unwrap()
                .iter()
                .map(|q| [q[0].as_f64().unwrap(), q[1].as_f64().unwrap(), q[2].as_f64().unwrap()])
                .collect();
            assert_eq!(plan.len(), 8, "{token} {name}");
            assert_eq!(expected_plan.len(), 8, "{token} {name} expected");
            // Our plans equal navsim's: the constant-velocity one (float32) exactly, the others within 1e-9.
            for (p, q) in plan.iter().zip(&expected_plan) {
                for i in 0..3 {
                    if *name == "constant_velocity" {
                        assert_eq!(p[i], q[i], "{token} {name} plan");
                    } else {
                        assert!((p[i] - q[i]).abs() <= 1e-9, "{token} {name} plan: {} vs {}", p[i], q[i]);
                    }
                }
            }
            // Score our plans.
            let mut c = cache.clone();
            c.trajectory = plan.clone();
            if let Some(prev) = caches.get(&prev_token) {
                let mut p = prev.clone();
                let prev_scene = scenes.iter().find(|x| x.token() == prev_token).expect("scored token");
                p.trajectory = match *name {
                    "human" => human_plan(prev_scene),
                    "constant_velocity" => constant_velocity_plan(prev_scene),
                    _ => pdm_closed_plan(prev).unwrap(),
                };
                c.prev = Some(Box::new(p));
            }
            let r = PreparedCache::new(&c).unwrap().score_v2(&c.trajectory, V2Options::default()).unwrap();
            let e = &e_scores[name];
            let sum = &summary["agents"][name]["per_token"][token];
            let sc = &r.scores;
            for (key, ours) in [
                ("no_at_fault_collisions", sc.nc),
                ("drivable_area_compliance", sc.dac),
                ("driving_direction_compliance", sc.ddc),
                ("traffic_light_compliance", sc.tlc),
                ("time_to_collision_within_bound", sc.ttc),
                ("lane_keeping", sc.lk),
                ("history_comfort", sc.hc),
            ] {
                assert_eq!(ours, e[key].as_f64().unwrap(), "{token} {name} {key}");
                assert_eq!(ours, sum[key].as_f64().unwrap(), "{token} {name} summary {key}");
            }
            let close = |a: f64, b: &Value, what: &str| {
                let b = b.as_f64().unwrap();
                assert!((a - b).abs() <= 1e-9, "{token} {name} {what}: {a} vs {b}");
            };
            close(sc.ep, &e["ego_progress"], "ego_progress");
            close(r.pdm_score_column, &e["pdm_score"], "pdm_score");
            close(r.multiplicative, &e["multiplicative_metrics_prod"], "multiplicative");
            match sum["two_frame_extended_comfort"].as_f64() {
                Some(ec) => assert_eq!(r.ec, Some(ec), "{token} {name} EC"),
                None => assert_eq!(r.ec, None, "{token} {name} EC"),
            }
            close(r.epdms, &sum["score"], "score");
            *epdms_sum.entry(name).or_default() += r.epdms;
            // Simulated states within 1e-9.
            let states = e["simulated_states"].as_array().unwrap();
            assert_eq!(r.states.len(), states.len());
            for (a, b) in r.states.iter().zip(states) {
                for i in 0..11 {
                    let b = b[i].as_f64().unwrap();
                    assert!((a[i] - b).abs() <= 1e-9, "{token} {name} state[{i}]: {} vs {b}", a[i]);
                }
            }
        }
    }
    // The averages of the README: human 0.9696, constant velocity 0.4065, PDM-Closed 0.7895.
    let n = scenes.len() as f64;
    assert!((epdms_sum["human"] / n - 0.9696).abs() < 5e-5);
    assert!((epdms_sum["constant_velocity"] / n - 0.4065).abs() < 5e-5);
    assert!((epdms_sum["pdm_closed"] / n - 0.7895).abs() < 5e-5);
}
