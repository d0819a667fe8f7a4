//! PDM-Closed (navsim's `PDMClosedPlanner` as the metric cache runs it, PDMS.md §7): the route centerline and
//! its lateral offsets (±1 m), each unrolled with five IDM policies (0.2 … 1.0 × the speed limit of the
//! starting lane) against a constant-velocity forecast of the current objects and the red lights on the
//! route, simulated with the scorer's LQR tracker + bicycle model and scored by the v2 scorer (no history,
//! no human filter). The output is the best proposal's *unsimulated* path states for 5 s (51 states), which
//! is what a metric cache stores as `pdm_reference`: its first state lies on the chosen path, not at the ego.
//!
//! ```no_run
//! use drivestack_pdm::closed::{plan, PdmClosedConfig, PdmClosedInput};
//! # fn input() -> PdmClosedInput { unimplemented!() }
//! let out = plan(&input(), &PdmClosedConfig::default())?;
//! println!("proposal {} of {}, first row {:?}", out.best, out.scores.len(), out.trajectory[0]);
//! # Ok::<(), drivestack_pdm::PdmError>(())
//! ```

pub mod forecast;
pub mod generator;
pub mod geometry;
pub mod path;

use crate::cache::{AgentType, MapObject};
use crate::centerline::Centerline;
use crate::context::{map_polygon, DrivableMap, Version};
use crate::error::{PdmError, Result};
use crate::metrics::evaluate;
use crate::score::{ep_v2, v2_subscores};
use crate::simulator::simulate;
use crate::state::{idx, State, NUM_STATES};
use drivestack_scene::geom::{normalize_angle, Point2, Pose2};
use drivestack_scene::PACIFICA;
use forecast::Forecast;
use generator::Generator;
use path::PdmPath;
use serde::{Deserialize, Serialize};

/// Steps of the output trajectory (`trajectory_sampling` 50 × 0.1 s).
pub const TRAJECTORY_STEPS: usize = 50;
/// Steps of a proposal (`proposal_sampling` 40 × 0.1 s).
pub const PROPOSAL_STEPS: usize = NUM_STATES - 1;

/// The metric cache's PDM-Closed parameters (`MetricCacheProcessor`, PDMS.md §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PdmClosedConfig {
    pub speed_limit_fractions: Vec<f64>,
    /// Free-driving speed when the starting lane has no speed limit (m/s).
    pub fallback_target_velocity: f64,
    pub min_gap_to_lead_agent: f64,
    pub headway_time: f64,
    pub accel_max: f64,
    pub decel_max: f64,
    /// Offsets of the extra paths (m, positive = left).
    pub lateral_offsets: Vec<f64>,
    /// Objects farther from the ego centre are ignored (m).
    pub map_radius: f64,
}

impl Default for PdmClosedConfig {
    fn default() -> Self {
        Self {
            speed_limit_fractions: vec![0.2, 0.4, 0.6, 0.8, 1.0],
            fallback_target_velocity: 15.0,
            min_gap_to_lead_agent: 1.0,
            headway_time: 1.5,
            accel_max: 1.5,
            decel_max: 3.0,
            lateral_offsets: vec![-1.0, 1.0],
            map_radius: 100.0,
        }
    }
}

/// A tracked object at t = 0 (box centre, global frame; velocity global, zero for static objects).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedObject {
    pub token: String,
    #[serde(rename = "type")]
    pub kind: AgentType,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub length: f64,
    pub width: f64,
    pub vx: f64,
    pub vy: f64,
}

/// What PDM-Closed needs of a scene: what a metric cache holds, plus the current objects, the red lane
/// connectors of the current frame and the starting lane's speed limit.
#[derive(Debug, Clone, PartialEq)]
pub struct PdmClosedInput {
    pub t0_us: i64,
    /// Full initial ego state (rear axle, [`crate::state::idx`] order).
    pub ego: State,
    /// Drivable map (the metric cache's `map`).
    pub map: Vec<MapObject>,
    /// Lanes and lane connectors of the (corrected) route.
    pub route_lane_ids: Vec<String>,
    /// `[x, y, heading]` of the route centerline (the Dijkstra path over the route lanes' baselines).
    pub centerline: Vec<[f64; 3]>,
    /// Speed limit of the starting lane ([`starting_lane`]); `None` → the fallback velocity.
    pub speed_limit_mps: Option<f64>,
    pub objects: Vec<TrackedObject>,
    /// Lane connectors whose light is red now (only those on the route matter).
    pub red_lane_connectors: Vec<String>,
}

/// PDM-Closed's result.
#[derive(Debug, Clone, PartialEq)]
pub struct PdmClosedOutput {
    /// `[dt, x, y, heading]` for dt = 0 … 5.0 s (51 rows): the `pdm_reference` of a metric cache.
    pub trajectory: Vec<[f64; 4]>,
    /// Index of the chosen proposal (path `best / 5`, policy `best % 5`; path 0 = centerline, then the offsets).
    pub best: usize,
    /// navsim's `pdm_score` column of every proposal.
    pub scores: Vec<f64>,
    /// The simulated states of every proposal (41 each).
    pub simulated: Vec<Vec<State>>,
}

/// The state `[t, x, y, heading]` of a PDM-Closed trajectory (or a metric cache's `pdm_reference`) at `t` s, if
/// it has one at that time.
pub fn reference_at(reference: &[[f64; 4]], t: f64) -> Option<[f64; 4]> {
    reference.iter().find(|s| (s[0] - t).abs() < 1e-9).copied()
}

/// A PDM-Closed trajectory as an 8-pose plan: its states at 0.5 … 4.0 s relative to the ego's rear-axle pose
/// `ego` (global frame). An error names a sample time the trajectory lacks.
pub fn ego_local_plan(reference: &[[f64; 4]], ego: Pose2) -> Result<Vec<[f64; 3]>> {
    (1..=8)
        .map(|k| {
            let t = 0.5 * k as f64;
            let r = reference_at(reference, t).ok_or(PdmError::MissingReferenceState { t })?;
            let p = ego.relative(Pose2::new(r[1], r[2], r[3]));
            Ok([p.x, p.y, p.heading])
        })
        .collect()
}

/// Runs PDM-Closed. Errors on a centerline of fewer than 2 points, non-finite input or an empty policy list.
pub fn plan(input: &PdmClosedInput, config: &PdmClosedConfig) -> Result<PdmClosedOutput> {
    validate(input, config)?;
    let centre = PdmPath::new(&input.centerline);
    let mut paths = vec![centre];
    for &offset in &config.lateral_offsets {
        let shifted: Vec<[f64; 3]> = input
            .centerline
            .iter()
            .map(|p| {
                let theta = p[2] + std::f64::consts::PI / 2.0;
                [p[0] + theta.cos() * offset, p[1] + theta.sin() * offset, p[2]]
            })
            .collect();
        paths.push(PdmPath::new(&shifted));
    }
    let forecast = Forecast::new(input, config);
    let ego = Pose2::new(input.ego[idx::X], input.ego[idx::Y], input.ego[idx::HEADING]);
    let mut generator = Generator::new(&paths, &forecast, config, input.speed_limit_mps, TRAJECTORY_STEPS);
    generator.generate(ego, input.ego[idx::VX], PROPOSAL_STEPS);

    let map = DrivableMap::from_parts(&input.map, &input.route_lane_ids);
    let centerline = Centerline::new(input.centerline.iter().map(|p| Point2::new(p[0], p[1])).collect());
    let observation = forecast.observation();
    let mut simulated = Vec::with_capacity(generator.se2.len());
    let mut evals = Vec::with_capacity(generator.se2.len());
    for se2 in &generator.se2 {
        let reference: Vec<State> = se2[..NUM_STATES]
            .iter()
            .map(|s| {
                let mut r = [0.0; 11];
                r[..3].copy_from_slice(s);
                r
            })
            .collect();
        let states = simulate(&input.ego, &reference)
            .ok_or_else(|| PdmError::invalid("centerline", "the simulator has no solution for the proposals"))?;
        evals.push(evaluate(&states, &map, &observation, &centerline, None, Version::V2));
        simulated.push(states);
    }
    let norm = evals.iter().map(|e| e.progress_raw * e.multiplicative(Version::V2)).fold(f64::NEG_INFINITY, f64::max);
    let scores: Vec<f64> = evals.iter().map(|e| v2_subscores(e, ep_v2(e.progress_raw, norm)).epdms(None)).collect();
    // np.argmax: the first maximum.
    let mut best = 0;
    for (i, &s) in scores.iter().enumerate() {
        if s > scores[best] {
            best = i;
        }
    }
    generator.extend(best, NUM_STATES);
    let trajectory = generator.se2[best]
        .iter()
        .enumerate()
        .map(|(k, s)| [(k as i64 * 100_000) as f64 / 1e6, s[0], s[1], s[2]])
        .collect();
    Ok(PdmClosedOutput { trajectory, best, scores, simulated })
}

fn validate(input: &PdmClosedInput, config: &PdmClosedConfig) -> Result<()> {
    if config.speed_limit_fractions.is_empty() {
        return Err(PdmError::invalid("speed_limit_fractions", "needs at least one IDM policy"));
    }
    if input.centerline.len() < 2 {
        return Err(PdmError::invalid("centerline", "needs at least 2 points"));
    }
    if input.centerline.iter().flatten().any(|v| !v.is_finite()) {
        return Err(PdmError::invalid("centerline", "non-finite value"));
    }
    if input.ego.iter().any(|v| !v.is_finite()) {
        return Err(PdmError::invalid("ego", "non-finite value"));
    }
    for (i, o) in input.objects.iter().enumerate() {
        if ![o.x, o.y, o.heading, o.length, o.width, o.vx, o.vy].iter().all(|v| v.is_finite()) {
            return Err(PdmError::invalid(format!("objects[{i}]"), "non-finite value"));
        }
    }
    if input.speed_limit_mps.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
        return Err(PdmError::invalid("speed_limit_mps", "must be finite and > 0"));
    }
    Ok(())
}

/// A route lane as the starting-lane search sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteLane<'a> {
    pub id: &'a str,
    /// `[x, y, heading]` baseline vertices.
    pub baseline: &'a [[f64; 3]],
}

/// The starting lane (`_get_starting_lane`): among the route lanes whose polygon (in `map`) touches the
/// rear axle, the one whose nearest baseline vertex has the smallest heading error; else the first route lane
/// containing the ego centre, else the route lane polygon closest to the ego footprint. `None` when no route
/// lane has a polygon in `map`.
pub fn starting_lane(ego: Pose2, map: &[MapObject], lanes: &[RouteLane<'_>]) -> Option<usize> {
    let polygon = |id: &str| map.iter().find(|m| m.token == id && m.kind.is_lane()).map(map_polygon);
    let mut best: Option<(f64, usize)> = None;
    for (i, l) in lanes.iter().enumerate() {
        let Some(poly) = polygon(l.id) else { continue };
        if !poly.covers(ego.position()) || l.baseline.is_empty() {
            continue;
        }
        let mut nearest = (f64::INFINITY, 0usize);
        for (j, b) in l.baseline.iter().enumerate() {
            let d = ((ego.x - b[0]).powi(2) + (ego.y - b[1]).powi(2)).sqrt();
            if d < nearest.0 {
                nearest = (d, j);
            }
        }
        let err = normalize_angle(l.baseline[nearest.1][2] - ego.heading).abs();
        if best.is_none_or(|(e, _)| err < e) {
            best = Some((err, i));
        }
    }
    if let Some((_, i)) = best {
        return Some(i);
    }
    let footprint = PACIFICA.footprint(ego).polygon();
    let center = PACIFICA.footprint(ego).center.position();
    let mut closest: Option<(f64, usize)> = None;
    for (i, l) in lanes.iter().enumerate() {
        let Some(poly) = polygon(l.id) else { continue };
        if poly.contains(center) {
            return Some(i);
        }
        let d = geometry::polygon_distance(&poly, &footprint);
        if closest.is_none_or(|(c, _)| d < c) {
            closest = Some((d, i));
        }
    }
    closest.map(|(_, i)| i)
}
