//! Why does a planner fail traffic-light compliance (TLC)? For every scene of a dataset split where the
//! PDM-Closed reference (or the expert) scores TLC 0, this probe finds the first step at which the simulated
//! ego footprint touches a red on-route lane connector and says why it got there:
//!
//! - `inside_at_t0`: the footprint already overlaps that connector at t = 0 (the ego entered it before the light
//!   turned red, or stands on it);
//! - `red_at_t0_cannot_stop`: red at t = 0, ahead of the ego, but stopping short of it needs more than the IDM's
//!   3 m/s² deceleration;
//! - `red_at_t0_planner`: red at t = 0, stoppable, and the planner still entered it (a planner bug candidate);
//! - `turns_red_from_yellow` / `turns_red_from_green`: not red at t = 0 (what PDM-Closed sees, like navsim's
//!   iteration-0 `traffic_light_data`), red when the ego gets there; with the light's state at t = 0.
//!
//! Usage: `cargo run -p drivestack-pdm --release --example tlc_probe -- <dataset dir> [split] [planner]` with
//! planner `pdm-closed` (default), `expert`, or `yellow-as-red`: a counterfactual PDM-Closed whose input marks
//! the lights that are yellow at t = 0 as red (the scorer still sees the real lights). navsim's PDM-Closed
//! only knows RED (OpenScene stores `is_red`), so the counterfactual is not navsim's; it tells whether the
//! yellow phase explains the failures. Prints one line per failing scene, a table of causes per scene
//! situation and the mean EPDMS (without EC: each scene is scored alone).

use drivestack_pdm::closed::geometry::polygon_distance;
use drivestack_pdm::closed::PdmClosedConfig;
use drivestack_pdm::evaluate::{plan_scene, BaselinePlanner, SceneSet};
use drivestack_pdm::state::idx;
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::geom::Pose2;
use drivestack_scene::{LightState, Map, Scene, PACIFICA};
use rayon::prelude::*;
use std::collections::BTreeMap;

struct Failure {
    token: String,
    situations: Vec<String>,
    cause: &'static str,
    detail: String,
}

fn light_at(scene: &Scene, frame: usize, id: u64) -> Option<LightState> {
    scene.frames.get(frame)?.traffic_lights.iter().find(|l| l.lane_connector_id == id).map(|l| l.state)
}

/// The planners the probe scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Planner {
    PdmClosed,
    Expert,
    YellowAsRed,
}

/// The scene with the current frame's yellow lights turned red (what the counterfactual PDM-Closed sees).
fn yellow_as_red(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    let ci = s.current_index();
    for l in &mut s.frames[ci].traffic_lights {
        if l.state == LightState::Yellow {
            l.state = LightState::Red;
        }
    }
    s
}

/// A scene's EPDMS (without EC) and, when TLC is 0, why; or why it could not be scored.
type Probed = Result<(f64, Option<Failure>), String>;

/// Scores `planner` on `scene` and explains a TLC of 0.
fn probe(scene: &Scene, map: &Map, planner: Planner) -> Probed {
    let cache = MetricCache::from_scene(scene, map).map_err(|e| e.to_string())?;
    let prepared = PreparedCache::new(&cache).map_err(|e| e.to_string())?;
    let plan = match planner {
        Planner::PdmClosed => plan_scene(&BaselinePlanner::PdmClosed, scene, map),
        Planner::Expert => plan_scene(&BaselinePlanner::Expert, scene, map),
        Planner::YellowAsRed => plan_scene(&BaselinePlanner::PdmClosed, &yellow_as_red(scene), map),
    }
    .map_err(|e| e.to_string())?;
    let r = prepared.score_v2(&plan, V2Options::default()).map_err(|e| e.to_string())?;
    if r.raw.tlc > 0.0 {
        return Ok((r.epdms, None));
    }
    let footprint = |t: usize| {
        let s = &r.states[t];
        PACIFICA.footprint(Pose2::new(s[idx::X], s[idx::Y], s[idx::HEADING])).polygon()
    };
    let route: std::collections::BTreeSet<&str> = cache.route_lane_ids.iter().map(String::as_str).collect();
    // The first (step, light) where the footprint touches a red on-route connector.
    let mut hit = None;
    'steps: for t in 0..r.states.len() {
        let fp = footprint(t);
        for l in &cache.traffic_lights {
            if !route.contains(l.lane_connector_id.as_str()) || !l.red.at(t) {
                continue;
            }
            let Ok(id) = l.lane_connector_id.parse::<u64>() else { continue };
            let Some(c) = map.connector(id) else { continue };
            if fp.intersects(&c.polygon) {
                hit = Some((t, id, l, c.polygon.clone()));
                break 'steps;
            }
        }
    }
    let Some((t_hit, id, light, poly)) = hit else {
        let f = Failure {
            token: scene.token.clone(),
            situations: scene.situations.iter().map(|s| s.name().to_string()).collect(),
            cause: "unexplained",
            detail: String::new(),
        };
        return Ok((r.epdms, Some(f)));
    };
    let ci = scene.current_index();
    let state0 = light_at(scene, ci, id);
    let first_red = (0..r.states.len()).find(|&t| light.red.at(t)).unwrap_or(0);
    let d0 = polygon_distance(&footprint(0), &poly);
    let v0 = r.states[0][idx::VX];
    let v_red = r.states[first_red][idx::VX];
    let d_red = polygon_distance(&footprint(first_red), &poly);
    let need = |v: f64, d: f64| if d > 0.0 { v * v / (2.0 * d) } else { f64::INFINITY };
    let cause = if d0 == 0.0 {
        "inside_at_t0"
    } else if state0 == Some(LightState::Red) {
        if need(v0, d0) > PdmClosedConfig::default().decel_max {
            "red_at_t0_cannot_stop"
        } else {
            "red_at_t0_planner"
        }
    } else if state0 == Some(LightState::Yellow) {
        "turns_red_from_yellow"
    } else {
        "turns_red_from_green"
    };
    let detail = format!(
        "connector {id} light@t0 {state0:?} red from {:.1} s, hit at {:.1} s; t0: v {v0:.2} m/s, gap {d0:.2} m \
         (needs {:.2} m/s²); at red: v {v_red:.2} m/s, gap {d_red:.2} m (needs {:.2} m/s²)",
        first_red as f64 * 0.1,
        t_hit as f64 * 0.1,
        need(v0, d0),
        need(v_red, d_red),
    );
    let f = Failure {
        token: scene.token.clone(),
        situations: scene.situations.iter().map(|s| s.name().to_string()).collect(),
        cause,
        detail,
    };
    Ok((r.epdms, Some(f)))
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: tlc_probe <dataset dir> [split] [pdm-closed|expert|yellow-as-red]";
    let dir = args.get(1).ok_or(usage)?;
    let split = args.get(2).map(String::as_str).unwrap_or("test");
    let planner = match args.get(3).map(String::as_str) {
        None | Some("pdm-closed") => Planner::PdmClosed,
        Some("expert") => Planner::Expert,
        Some("yellow-as-red") => Planner::YellowAsRed,
        Some(other) => return Err(format!("unknown planner {other:?}; {usage}")),
    };
    let ds = Dataset::open(dir).map_err(|e| e.to_string())?;
    let set = SceneSet::load(&ds, Some(split)).map_err(|e| e.to_string())?;
    let results: Vec<(usize, Probed)> = set
        .scenes
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let r = match set.maps.get(&s.map_name) {
                Some(m) => probe(s, m, planner),
                None => Err(format!("unknown map {}", s.map_name)),
            };
            (i, r)
        })
        .collect();
    let mut by_situation: BTreeMap<String, BTreeMap<&'static str, usize>> = BTreeMap::new();
    let mut scenes_per_situation: BTreeMap<String, usize> = BTreeMap::new();
    let mut failures = 0;
    let (mut epdms_sum, mut scored) = (0.0, 0usize);
    for (i, r) in &results {
        let scene = &set.scenes[*i];
        let tags: Vec<String> = if scene.situations.is_empty() {
            vec!["(none)".to_string()]
        } else {
            scene.situations.iter().map(|s| s.name().to_string()).collect()
        };
        for t in &tags {
            *scenes_per_situation.entry(t.clone()).or_default() += 1;
        }
        match r {
            Err(e) => println!("{} error: {e}", scene.token),
            Ok((epdms, None)) => {
                epdms_sum += epdms;
                scored += 1;
            }
            Ok((epdms, Some(f))) => {
                epdms_sum += epdms;
                scored += 1;
                failures += 1;
                println!("{} [{}] {}: {}", f.token, f.situations.join(","), f.cause, f.detail);
                for t in &tags {
                    *by_situation.entry(t.clone()).or_default().entry(f.cause).or_default() += 1;
                }
            }
        }
    }
    println!(
        "\n{} scenes, {scored} scored, {failures} with TLC 0 ({planner:?}); mean EPDMS without EC {:.4}",
        set.scenes.len(),
        epdms_sum / scored.max(1) as f64
    );
    println!("situation (scenes): failures by cause (a scene counts once per situation tag)");
    for (s, n) in &scenes_per_situation {
        let causes = by_situation.get(s).map(|m| format!("{m:?}")).unwrap_or_else(|| "{}".to_string());
        println!("  {s} ({n}): {causes}");
    }
    Ok(())
}
