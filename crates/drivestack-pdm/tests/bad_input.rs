//! Bad input gives a typed error naming the field (or a documented score), never a panic.

mod common;
use common::*;
use drivestack_pdm::{MetricCache, PdmError, PreparedCache, V2Options};
use serde_json::Value;

fn cv_free_json() -> Value {
    serde_json::from_str(&std::fs::read_to_string(scenario_path("cv_free")).expect("file")).expect("json")
}

fn parse(v: &Value) -> Result<MetricCache, PdmError> {
    MetricCache::from_json_str(&v.to_string())
}

#[test]
fn non_finite_poses_are_rejected_with_their_index() {
    let cache = MetricCache::read(scenario_path("cv_free")).expect("reads");
    let p = PreparedCache::new(&cache).expect("prepares");
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut t = cache.trajectory.clone();
        t[3][2] = bad;
        let e = p.score_v2(&t, V2Options::default()).expect_err("non-finite pose");
        assert_eq!(e.field(), Some("trajectory[3]"), "{e}");
        assert!(e.to_string().contains("non-finite"), "{e}");
    }
    let mut c = cache.clone();
    c.ego.vx = f64::NAN;
    assert_eq!(PreparedCache::new(&c).expect_err("nan ego").field(), Some("ego"));
    let mut c = cache.clone();
    c.human_trajectory.as_mut().expect("human")[0][0] = f64::INFINITY;
    assert_eq!(PreparedCache::new(&c).expect_err("inf human").field(), Some("human_trajectory[0]"));
}

#[test]
fn wrong_trajectory_length_is_an_error() {
    let cache = MetricCache::read(scenario_path("cv_free")).expect("reads");
    let p = PreparedCache::new(&cache).expect("prepares");
    let e = p.score_v2(&cache.trajectory[..7], V2Options::default()).expect_err("7 poses");
    assert_eq!(e.field(), Some("trajectory"));
    assert!(e.to_string().contains("has 7 poses, needs 8"), "{e}");
    let mut batch = vec![cache.trajectory.clone(); 3];
    batch[1].push([1.0, 2.0, 3.0]);
    let e = p.score_v2_batch(&batch, V2Options::default()).expect_err("bad batch member");
    assert_eq!(e.field(), Some("trajectories[1]"), "{e}");
    let mut v = cv_free_json();
    v["trajectory"].as_array_mut().expect("list").pop();
    assert_eq!(parse(&v).expect_err("json 7 poses").field(), Some("trajectory"));
}

#[test]
fn unknown_map_and_agent_types_name_the_field() {
    let mut v = cv_free_json();
    v["map"][2]["type"] = Value::from("SIDEWALK");
    let e = parse(&v).expect_err("unknown map type");
    assert!(matches!(e, PdmError::Json { .. }), "{e:?}");
    assert_eq!(e.field(), Some("map[2].type"));
    assert!(e.to_string().contains("SIDEWALK"), "{e}");
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(scenario_path("crossing_pedestrian")).expect("f")).expect("j");
    v["agents"][0]["type"] = Value::from("unicorn");
    assert_eq!(parse(&v).expect_err("unknown agent type").field(), Some("agents[0].type"));
}

#[test]
fn agent_state_arrays_of_the_wrong_length_are_errors() {
    let text = std::fs::read_to_string(scenario_path("crossing_pedestrian")).expect("f");
    let mut v: Value = serde_json::from_str(&text).expect("j");
    v["agents"][0]["states"].as_array_mut().expect("list").truncate(30);
    let e = parse(&v).expect_err("30 states");
    assert_eq!(e.field(), Some("agents[0].states"));
    assert!(e.to_string().contains("has 30 entries"), "{e}");
    let mut v: Value = serde_json::from_str(&text).expect("j");
    v["agents"][0]["states"][3] = serde_json::json!([1.0, 2.0, 3.0, 4.0]);
    let e = parse(&v).expect_err("4 numbers");
    assert_eq!(e.field(), Some("agents[0].states[3]"), "{e}");
    // 41 states are enough for v2; v1 then is a clear error, not a silently shorter horizon.
    let mut v: Value = serde_json::from_str(&text).expect("j");
    v["agents"][0]["states"].as_array_mut().expect("list").truncate(41);
    let cache = parse(&v).expect("41 states parse");
    let p = PreparedCache::new(&cache).expect("prepares");
    assert!(p.score_v2(&cache.trajectory, V2Options::default()).is_ok());
    let e = p.score_v1(&cache.trajectory).expect_err("v1 needs 51");
    assert!(e.to_string().contains("51"), "{e}");
}

#[test]
fn an_empty_map_scores_as_off_road_without_panicking() {
    // Documented score: no drivable polygon → every corner off-road → DAC 0 → EPDMS 0; every step is
    // "oncoming" (no route lane), so DDC counts the whole motion.
    let mut cache = MetricCache::read(scenario_path("cv_free")).expect("reads");
    cache.map.clear();
    let p = PreparedCache::new(&cache).expect("prepares");
    let r = p.score_v2(&cache.trajectory, V2Options { human_filter: false }).expect("scores");
    assert_eq!(r.scores.dac, 0.0);
    assert_eq!(r.scores.ddc, 0.0);
    assert_eq!(r.epdms, 0.0);
    assert!(r.eval.ego_areas.iter().all(|a| a.non_drivable && a.oncoming));
    // With the filter the human (equally off-road) lifts DAC and DDC to 1: the filter's documented effect.
    let f = p.score_v2(&cache.trajectory, V2Options { human_filter: true }).expect("scores");
    assert_eq!((f.scores.dac, f.scores.ddc), (1.0, 1.0));
    assert_eq!(p.score_v1(&cache.trajectory).expect("v1").pdms, 0.0);
}

#[test]
fn other_malformed_input() {
    let e = MetricCache::read(reference_dir().join("no_such_file.json")).expect_err("missing");
    assert!(matches!(e, PdmError::Io { .. }) && e.to_string().contains("no_such_file.json"), "{e}");
    let e = MetricCache::from_json_str("{\"t0_us\": 5,").expect_err("truncated");
    assert!(matches!(e, PdmError::Json { .. }), "{e:?}");
    let mut v = cv_free_json();
    v["centerline"] = serde_json::json!([[0.0, 0.0, 0.0]]);
    assert_eq!(parse(&v).expect_err("1-point centerline").field(), Some("centerline"));
    let mut v = cv_free_json();
    v["map"][0]["polygon"] = serde_json::json!([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]);
    assert_eq!(parse(&v).expect_err("2-vertex ring").field(), Some("map[0].polygon"));
    let mut v = cv_free_json();
    v["prev"]["trajectory"][0] = serde_json::json!([1.0, 2.0]);
    assert_eq!(parse(&v).expect_err("short pose").field(), Some("prev.trajectory[0]"));
    // Huge but finite poses: an error or a score, never a panic.
    let cache = MetricCache::read(scenario_path("cv_free")).expect("reads");
    let p = PreparedCache::new(&cache).expect("prepares");
    let huge = vec![[1e300, -1e300, 1e10]; 8];
    let _ = p.score_v2(&huge, V2Options::default());
    let _ = p.score_v1(&huge);
}

#[test]
fn json_round_trip_is_the_identity() {
    for name in scenario_names() {
        let text = std::fs::read_to_string(scenario_path(&name)).expect("file");
        let a = MetricCache::from_json_str(&text).expect("parses");
        let b = MetricCache::from_json_str(&a.to_json_string(true)).expect("reparses");
        assert_eq!(a, b, "{name}");
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("c.json");
        a.write(&path).expect("writes");
        assert_eq!(MetricCache::read(&path).expect("reads"), a);
        // The written JSON holds the same values as the original file (field for field).
        let orig: Value = serde_json::from_str(&text).expect("json");
        let back: Value = serde_json::from_str(&a.to_json_string(false)).expect("json");
        for key in ["t0_us", "ego", "route_lane_ids", "trajectory", "pdm_reference", "centerline"] {
            assert_eq!(
                orig[key].to_string().replace(".0", ""),
                back[key].to_string().replace(".0", ""),
                "{name}.{key}"
            );
        }
    }
}
