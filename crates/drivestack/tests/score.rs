//! `drivestack score` end to end: a generated 2-log dataset scored with the expert and constant-velocity
//! planners (table, JSON, per-token CSV), one metric cache with a batch of trajectories, and `bench score`.

use std::path::Path;
mod common;
use common::{drivestack, ok};

fn json_line(s: &str) -> serde_json::Value {
    serde_json::from_str(s.lines().last().expect("a line")).expect("JSON")
}

/// The split with the most scenes.
fn busiest_split(dir: &Path) -> (String, u64) {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let per = m["counts"]["scenes_per_split"].as_object().expect("counts").clone();
    per.into_iter().map(|(k, v)| (k, v.as_u64().unwrap())).max_by_key(|(_, v)| *v).expect("a split")
}

#[test]
fn dataset_scores_expert_above_constant_velocity_and_writes_navsim_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    ok(&["generate", "--out", ds.to_str().unwrap(), "--logs", "2", "--seed", "5", "--images", "none"]);
    let (split, n) = busiest_split(&ds);
    assert!(n > 0);
    let mut scores = Vec::new();
    let mut pdms = Vec::new();
    for planner in ["expert", "constant-velocity", "pdm-closed"] {
        let csv = tmp.path().join(format!("{planner}.csv"));
        let out = ok(&[
            "score",
            "--dataset",
            ds.to_str().unwrap(),
            "--split",
            &split,
            "--planner",
            planner,
            "--csv",
            csv.to_str().unwrap(),
            "--json",
        ]);
        let v = json_line(&out);
        assert_eq!(v["scenes"].as_u64(), Some(n));
        assert_eq!(v["scored"].as_u64(), Some(n), "{planner}: {out}");
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some(
                "token,valid,no_at_fault_collisions,drivable_area_compliance,driving_direction_compliance,\
                 traffic_light_compliance,ego_progress,time_to_collision_within_bound,lane_keeping,history_comfort,\
                 two_frame_extended_comfort,score"
            )
        );
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len() as u64, n);
        // The mean of the CSV's score column is the reported EPDMS.
        let mean: f64 =
            rows.iter().map(|r| r.rsplit(',').next().unwrap().parse::<f64>().unwrap()).sum::<f64>() / n as f64;
        let epdms = v["epdms"].as_f64().unwrap();
        assert!((mean - epdms).abs() < 1e-9, "{planner}: {mean} vs {epdms}");
        scores.push(epdms);
        // The world cuts navtest scenes (10 future frames): every scene has 5 s of agent futures for v1.
        assert_eq!(v["scored_v1"].as_u64(), Some(n), "{planner}: {out}");
        pdms.push(v["pdms_v1"].as_f64().expect("PDMS v1"));
    }
    println!("PDMS expert {:.3}, constant velocity {:.3}, PDM-Closed {:.3}", pdms[0], pdms[1], pdms[2]);
    assert!(pdms[0] > pdms[1] + 0.05, "PDMS expert {} vs constant velocity {}", pdms[0], pdms[1]);
    println!("EPDMS expert {:.3}, constant velocity {:.3}, PDM-Closed {:.3}", scores[0], scores[1], scores[2]);
    assert!(scores[0] > 0.8, "expert EPDMS {}", scores[0]);
    assert!(scores[0] > scores[1] + 0.1, "expert {} vs constant velocity {}", scores[0], scores[1]);
    // The table names every column.
    let table = ok(&["score", "--dataset", ds.to_str().unwrap(), "--split", &split, "--planner", "expert"]);
    for col in ["NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS", "PDMS"] {
        assert!(table.contains(col), "{col} missing:\n{table}");
    }
}

#[test]
fn cache_batch_scores_every_trajectory_and_rejects_bad_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = Path::new(env!("CARGO_MANIFEST_DIR")).join("../drivestack-pdm/tests/reference/scenarios/cv_free.json");
    let ts = tmp.path().join("t.json");
    let straight: Vec<[f64; 3]> = (1..=8).map(|k| [4.0 * k as f64, 0.0, 0.0]).collect();
    let off: Vec<[f64; 3]> = (1..=8).map(|k| [2.0 * k as f64, 6.0 * k as f64, 1.2]).collect();
    std::fs::write(&ts, serde_json::to_string(&vec![straight, off]).unwrap()).unwrap();
    let out = ok(&[
        "score",
        "--cache",
        cache.to_str().unwrap(),
        "--trajectories",
        ts.to_str().unwrap(),
        "--json",
        "--states",
    ]);
    let rows: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1]["dac"].as_f64(), Some(0.0));
    assert!(rows[0]["c"].is_null() && rows[0]["states"].as_array().unwrap().len() == 41);
    let v1 = ok(&["score", "--cache", cache.to_str().unwrap(), "--metric", "v1", "--json"]);
    let r = json_line(&v1);
    assert!(r["lk"].is_null() && r["c"].is_number());
    // A trajectory of 7 poses: an error naming the field.
    std::fs::write(&ts, "[[[1,0,0],[2,0,0],[3,0,0],[4,0,0],[5,0,0],[6,0,0],[7,0,0]]]").unwrap();
    let bad = drivestack(&["score", "--cache", cache.to_str().unwrap(), "--trajectories", ts.to_str().unwrap()]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("trajectories[0]"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}

#[test]
fn bench_score_prints_both_figures() {
    let out = ok(&["bench", "score", "--runs", "1", "--json"]);
    let names: Vec<String> = out
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["bench"].as_str().unwrap().into())
        .collect();
    assert_eq!(names, ["score_batch_256", "score_single_human_filter"]);
}
