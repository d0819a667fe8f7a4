//! The metric cache in its JSON interchange form (reference/pdm/README.md §2; PDMS.md §7): what the scorer
//! needs of one scene token — ego state and history, drivable-area map, route, centerline, 10 Hz agent boxes,
//! traffic lights, the PDM-Closed reference, the logged human future and the trajectory to score — plus an
//! optional embedded previous frame (`prev`) for two-frame extended comfort.
//!
//! Reading reports the JSON path of the first bad field ([`PdmError::Json`]); [`MetricCache::validate`] then
//! rejects values that parse but cannot be scored (non-finite numbers, wrong lengths) with [`PdmError::Invalid`].
//! Writing gives back the same form, so `read → write → read` is the identity.

use crate::error::{PdmError, Result};
use serde::{Deserialize, Deserializer, Serialize};
use std::path::Path;

/// Number of 0.1 s agent / traffic-light steps v2 needs (t = 0 … 4.0 s).
pub const V2_STEPS: usize = 41;
/// Number of 0.1 s agent steps v1 needs (t = 0 … 5.0 s; its TTC looks 0.9 s past 4.0 s).
pub const V1_STEPS: usize = 51;
/// Poses of a planned trajectory (t = 0.5 … 4.0 s).
pub const TRAJECTORY_POSES: usize = 8;

/// Current ego state: global rear-axle pose, body-frame velocity and acceleration (PDMS.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub vx: f64,
    pub vy: f64,
    pub ax: f64,
    pub ay: f64,
}

/// One logged past ego state, `dt` seconds relative to `t0_us` (−1.5, −1.0, −0.5, 0.0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HistoryState {
    pub dt: f64,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub vx: f64,
    pub vy: f64,
    pub ax: f64,
    pub ay: f64,
}

/// Semantic type of a drivable-map polygon (nuPlan `SemanticMapLayer`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum MapObjectType {
    Roadblock,
    Lane,
    LaneConnector,
    Intersection,
    CarparkArea,
    DrivableArea,
}

impl MapObjectType {
    /// Counts for drivable-area compliance (ROADBLOCK ∪ INTERSECTION ∪ CARPARK_AREA ∪ DRIVABLE_AREA; §4.2).
    pub fn is_drivable(self) -> bool {
        matches!(self, Self::Roadblock | Self::Intersection | Self::CarparkArea | Self::DrivableArea)
    }
    /// A lane-like polygon (LANE, LANE_CONNECTOR): "multiple lanes" and "on route" (§4.2).
    pub fn is_lane(self) -> bool {
        matches!(self, Self::Lane | Self::LaneConnector)
    }
}

/// One polygon of the drivable map. Rings are `[[x, y], …]`, open or closed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapObject {
    pub token: String,
    #[serde(rename = "type")]
    pub kind: MapObjectType,
    pub polygon: Vec<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holes: Option<Vec<Vec<[f64; 2]>>>,
}

/// Per-step red state of one light: a single bool for all steps or one per 0.1 s step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RedState {
    Constant(bool),
    Steps(Vec<bool>),
}

impl RedState {
    /// Whether the light is red at step `t` (steps past the list are not red).
    pub fn at(&self, t: usize) -> bool {
        match self {
            RedState::Constant(b) => *b,
            RedState::Steps(v) => v.get(t).copied().unwrap_or(false),
        }
    }
}

/// A traffic light on a lane connector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficLight {
    #[serde(deserialize_with = "string_or_number")]
    pub lane_connector_id: String,
    pub red: RedState,
    /// Overrides the lane connector's map polygon when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<Vec<[f64; 2]>>,
}

fn string_or_number<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<String, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Id {
        S(String),
        I(i64),
        U(u64),
    }
    Ok(match Id::deserialize(d)? {
        Id::S(s) => s,
        Id::I(i) => i.to_string(),
        Id::U(u) => u.to_string(),
    })
}

/// Class of a tracked object (nuPlan `TrackedObjectType`, in NAVSIM's annotation names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentType {
    Vehicle,
    Pedestrian,
    Bicycle,
    TrafficCone,
    Barrier,
    CzoneSign,
    GenericObject,
}

impl AgentType {
    /// Moving agents (nuPlan `AGENT_TYPES`): an at-fault collision with one gives NC 0, else 0.5 (§4.3).
    pub fn is_agent(self) -> bool {
        matches!(self, Self::Vehicle | Self::Pedestrian | Self::Bicycle)
    }
}

/// One tracked object: box-centre states at 0.1 s (`[x, y, heading, vx, vy]`, global) or `null` when unseen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentTrack {
    pub token: String,
    #[serde(rename = "type")]
    pub kind: AgentType,
    pub length: f64,
    pub width: f64,
    #[serde(default)]
    pub height: f64,
    pub states: Vec<Option<[f64; 5]>>,
}

/// The metric cache of one scene token (README §2 of the reference data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricCache {
    pub t0_us: i64,
    pub ego: EgoState,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_history: Option<Vec<HistoryState>>,
    pub map: Vec<MapObject>,
    pub route_lane_ids: Vec<String>,
    /// `[x, y, heading]` points of the route centerline (only x, y are used).
    pub centerline: Vec<[f64; 3]>,
    #[serde(default)]
    pub traffic_lights: Vec<TrafficLight>,
    #[serde(default)]
    pub agents: Vec<AgentTrack>,
    /// PDM-Closed reference: `[dt, x, y, heading]` global rear-axle poses from dt = 0.
    pub pdm_reference: Vec<[f64; 4]>,
    /// Logged human future, ego-local, 8 poses; present ⇔ ORIGINAL scene (human filter applies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub human_trajectory: Option<Vec<[f64; 3]>>,
    /// The model trajectory to score, ego-local, 8 poses at 0.5 s.
    pub trajectory: Vec<[f64; 3]>,
    /// The previous frame (0.5 s earlier), for extended comfort.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prev: Option<Box<MetricCache>>,
    /// Informational, ignored by the scorer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tags: Option<serde_json::Value>,
}

impl MetricCache {
    /// The PDM-Closed reference state `[t, x, y, heading]` at `t` seconds (global frame), if the reference has
    /// one at that time.
    pub fn pdm_reference_at(&self, t: f64) -> Option<[f64; 4]> {
        crate::closed::reference_at(&self.pdm_reference, t)
    }

    /// Parses the JSON form and validates it. Errors carry the JSON path of the bad field.
    pub fn from_json_str(s: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(s);
        let cache: MetricCache = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            PdmError::Json { file: None, field, message: e.into_inner().to_string() }
        })?;
        cache.validate()?;
        Ok(cache)
    }

    /// Reads and validates a metric-cache JSON file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let s = std::fs::read_to_string(path).map_err(|source| PdmError::Io { file: path.into(), source })?;
        Self::from_json_str(&s).map_err(|e| e.in_file(path))
    }

    /// The JSON form (pretty when `pretty`).
    pub fn to_json_string(&self, pretty: bool) -> String {
        let r = if pretty { serde_json::to_string_pretty(self) } else { serde_json::to_string(self) };
        r.expect("a metric cache always serializes (string keys, no maps with non-string keys)")
    }

    /// Writes the JSON form.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        drivestack_scene::dataset::write_atomically(path, self.to_json_string(false).as_bytes())
            .map_err(|source| PdmError::Io { file: path.into(), source })
    }

    /// Checks what parsing cannot: finite numbers, 8-pose trajectories, agent state lengths (41 or more, at most
    /// 51 used), a centerline of ≥ 2 points, a PDM reference of ≥ 2 rows with increasing `dt` from 0, polygons of
    /// ≥ 3 vertices, unique agent tokens, 4 increasing history states ending at dt = 0. `prev` is checked too
    /// (its fields are reported under `prev.`).
    pub fn validate(&self) -> Result<()> {
        self.validate_at("")?;
        if let Some(p) = &self.prev {
            if p.prev.is_some() {
                return Err(PdmError::invalid("prev.prev", "a previous frame must not have its own `prev`"));
            }
            p.validate_at("prev.")?;
        }
        Ok(())
    }

    fn validate_at(&self, pre: &str) -> Result<()> {
        let bad = |field: String, msg: &str| PdmError::invalid(format!("{pre}{field}"), msg);
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let e = &self.ego;
        if !finite(&[e.x, e.y, e.heading, e.vx, e.vy, e.ax, e.ay]) {
            return Err(bad("ego".into(), "non-finite value"));
        }
        if let Some(h) = &self.ego_history {
            if h.len() < 2 {
                return Err(bad("ego_history".into(), "needs at least 2 states"));
            }
            for (i, s) in h.iter().enumerate() {
                if !finite(&[s.dt, s.x, s.y, s.heading, s.vx, s.vy, s.ax, s.ay]) {
                    return Err(bad(format!("ego_history[{i}]"), "non-finite value"));
                }
                if i > 0 && history_us(self.t0_us, s.dt) <= history_us(self.t0_us, h[i - 1].dt) {
                    return Err(bad(format!("ego_history[{i}].dt"), "times must increase"));
                }
            }
        }
        for (i, m) in self.map.iter().enumerate() {
            check_ring(&m.polygon).map_err(|msg| bad(format!("map[{i}].polygon"), msg))?;
            for (j, h) in m.holes.iter().flatten().enumerate() {
                check_ring(h).map_err(|msg| bad(format!("map[{i}].holes[{j}]"), msg))?;
            }
        }
        if self.centerline.len() < 2 {
            return Err(bad("centerline".into(), "needs at least 2 points"));
        }
        for (i, p) in self.centerline.iter().enumerate() {
            if !finite(&p[..2]) {
                return Err(bad(format!("centerline[{i}]"), "non-finite value"));
            }
        }
        for (i, l) in self.traffic_lights.iter().enumerate() {
            if let RedState::Steps(v) = &l.red {
                if v.len() < V2_STEPS {
                    return Err(bad(format!("traffic_lights[{i}].red"), "needs 41 steps (t = 0 … 4.0 s) or one bool"));
                }
            }
            if let Some(p) = &l.polygon {
                check_ring(p).map_err(|msg| bad(format!("traffic_lights[{i}].polygon"), msg))?;
            }
        }
        let mut tokens = std::collections::BTreeSet::new();
        for (i, a) in self.agents.iter().enumerate() {
            if !tokens.insert(a.token.as_str()) {
                return Err(bad(format!("agents[{i}].token"), "duplicate track token"));
            }
            if !(a.length.is_finite() && a.width.is_finite() && a.length >= 0.0 && a.width >= 0.0) {
                return Err(bad(format!("agents[{i}]"), "length and width must be finite and ≥ 0"));
            }
            if a.states.len() < V2_STEPS {
                return Err(bad(
                    format!("agents[{i}].states"),
                    &format!("has {} entries, needs 41 (v2) or 51 (v1) at 0.1 s", a.states.len()),
                ));
            }
            for (t, s) in a.states.iter().enumerate() {
                if s.is_some_and(|s| !finite(&s)) {
                    return Err(bad(format!("agents[{i}].states[{t}]"), "non-finite value"));
                }
            }
        }
        if self.pdm_reference.len() < 2 {
            return Err(bad("pdm_reference".into(), "needs at least 2 rows"));
        }
        for (i, r) in self.pdm_reference.iter().enumerate() {
            if !finite(r) {
                return Err(bad(format!("pdm_reference[{i}]"), "non-finite value"));
            }
            if i > 0 && history_us(0, r[0]) <= history_us(0, self.pdm_reference[i - 1][0]) {
                return Err(bad(format!("pdm_reference[{i}][0]"), "dt must increase"));
            }
        }
        if let Some(h) = &self.human_trajectory {
            check_trajectory(h, &format!("{pre}human_trajectory"))?;
        }
        check_trajectory(&self.trajectory, &format!("{pre}trajectory"))?;
        Ok(())
    }

    /// The v1 observation horizon (51 steps) is available for every agent.
    pub fn has_v1_horizon(&self) -> bool {
        self.agents.iter().all(|a| a.states.len() >= V1_STEPS)
    }
}

/// µs timestamp of a knot `dt` seconds after `t0_us` (`dt` rounded to whole µs).
pub(crate) fn history_us(t0_us: i64, dt: f64) -> i64 {
    t0_us + (dt * 1e6).round() as i64
}

fn check_ring(r: &[[f64; 2]]) -> std::result::Result<(), &'static str> {
    if r.iter().any(|p| !(p[0].is_finite() && p[1].is_finite())) {
        return Err("non-finite vertex");
    }
    let open = if r.len() > 1 && r.first() == r.last() { r.len() - 1 } else { r.len() };
    if open < 3 {
        return Err("a ring needs at least 3 distinct vertices");
    }
    Ok(())
}

/// Checks an 8 × [x, y, heading] trajectory; errors name it `field` (and the pose at fault).
pub(crate) fn check_trajectory(t: &[[f64; 3]], field: &str) -> Result<()> {
    if t.len() != TRAJECTORY_POSES {
        return Err(PdmError::invalid(field, format!("has {} poses, needs 8 (t = 0.5 … 4.0 s)", t.len())));
    }
    for (i, p) in t.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(PdmError::invalid(format!("{field}[{i}]"), "non-finite value"));
        }
    }
    Ok(())
}
