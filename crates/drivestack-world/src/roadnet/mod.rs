//! Procedural NAVSIM / nuPlan-like road networks.
//!
//! [`generate_map`] draws, from a seeded [`ChaCha8Rng`], an arterial made of straight pieces and circular-arc
//! curves with 1–3 lanes per direction and 2–4 signalised intersections (4-way or T) whose cross streets have
//! 1–2 lanes per direction and 100–160 m arms that may curve. It fills every layer of [`MapLayers`] with a
//! complete lane graph (lane ↔ connector links, neighbours, roadblock ↔ roadblock-connector links, stop
//! lines, intersections) and returns, as plain data, what a traffic simulation needs besides: signal plans,
//! crosswalk walking paths, sidewalk paths, parking and shoulder spots, and connector conflicts.
//!
//! Geometry (per intersection, in its local frame with x along the arterial's forward direction):
//! - the arterial's lanes end at `x = ±(Wc + m)` and the cross street's at `y = ±(Wa + m)`, where `Wa`, `Wc` are
//!   the roads' half-widths and `m` = [`MapConfig::intersection_margin`];
//! - the intersection polygon is that box with concave curb fillets of radius `m` at the corners between two
//!   arms (a cross shape, as in the nuPlan-format fixture map); at a T the far side follows the curb straight.
//!   It reaches 0.25 m into every arm so that the lane ends (which lie on the box edge) are strictly inside the
//!   drivable area — a point on the shared edge of two polygons is inside neither;
//! - right turns are quarter circles of radius `m + w/2` centred on the fillet centre, left turns are arcs of
//!   the largest radius that fits plus a straight lead-in or lead-out, straights are straight;
//! - the fillet corners are walkway pads; crosswalks lie on every arm between the stop line and the cross
//!   street, and their walking paths run from pad to pad (or to the far-side sidewalk of a T).
//!
//! Ids are nuPlan-style integers in one range per layer (roadblocks 10001…, lanes 20001…, lane connectors
//! 30001…, roadblock connectors 40001…, boundaries 50001…, intersections 70001…, stop lines 71001…,
//! crosswalks 72001…, walkways 73001…, carpark areas 74001…, generic drivable areas 75001…, road segments
//! 76001…).
//!
//! Lanes at the outer ends of the map (arterial ends, arm ends) are dead ends: they have no incoming
//! (respectively outgoing) connectors; vehicles enter and leave the map there.

mod build;
mod config;
mod ids;
mod layout;
mod path;
mod routing;
mod signals;
#[cfg(test)]
mod tests;

pub use config::{MapConfig, MapConfigError};
pub use routing::{roadblock_route, route_length, shortest_route};
pub use signals::{PhaseClock, SignalPhase, SignalPlan};

use drivestack_scene::map::TurnType;
use drivestack_scene::{LightState, Map, MapId, MapLayers, Polyline, Pose2, TrafficLightStatus};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A crosswalk and the way pedestrians walk across it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    pub crosswalk_id: MapId,
    pub intersection_id: MapId,
    /// From the sidewalk on one side across the crosswalk to the other side (about 1 m vertex spacing). Both
    /// ends are vertices of the sidewalk paths of the intersection's corners.
    pub path: Polyline,
    /// Lane connectors whose polygons meet the crosswalk (vehicles on them must yield to walkers).
    pub connectors: Vec<MapId>,
}

/// Two lane connectors of one intersection whose polygons overlap (narrowed by 0.1 m per side, so that side by
/// side neighbours that only touch do not count) and that start from different lanes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConnectorConflict {
    pub intersection_id: MapId,
    /// The smaller id.
    pub a: MapId,
    pub b: MapId,
    /// Whether both lead into the same lane (a merge rather than a crossing).
    pub merge: bool,
}

/// A generated map: nuPlan layers plus the plain data a traffic simulation needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneratedMap {
    pub layers: MapLayers,
    /// One plan per intersection (every intersection is signalised).
    pub signals: Vec<SignalPlan>,
    /// One per crosswalk.
    pub crossings: Vec<Crossing>,
    /// Pedestrian paths along the walkways: one per road side, one around each intersection corner (through the
    /// ends of the crossings there), one along the far side of each T.
    pub sidewalk_paths: Vec<Polyline>,
    /// Centre poses of parking spots (2.6 m × 5.2 m, heading nose-in) inside the carpark area, if any.
    pub parking_spots: Vec<Pose2>,
    /// Poses 0.5 m outside the road edge, heading with the nearest lane, away from intersections and the
    /// driveway: places for traffic cones, barriers and signs that no vehicle path touches.
    pub shoulder_spots: Vec<Pose2>,
    /// Conflicting connector pairs, per intersection.
    pub conflicts: Vec<ConnectorConflict>,
    /// Right-of-way rank of every lane connector: 2 for straight and right turns, 1 for (permissive) left turns,
    /// which yield to rank 2.
    pub priorities: BTreeMap<MapId, u8>,
}

impl GeneratedMap {
    /// The map with its lookups and spatial index.
    pub fn to_map(&self) -> Map {
        Map::new(self.layers.clone())
    }

    /// The signal plan controlling a connector.
    pub fn plan_of(&self, connector_id: MapId) -> Option<&SignalPlan> {
        self.signals.iter().find(|p| p.phase_of(connector_id).is_some())
    }

    /// The light of a lane connector at time `t` seconds; `None` for ids no plan controls.
    pub fn light_state(&self, connector_id: MapId, t: f64) -> Option<LightState> {
        self.signals.iter().find_map(|p| p.state(connector_id, t))
    }

    /// Whether pedestrians may start crossing `crosswalk_id` at time `t`.
    pub fn walk_allowed(&self, crosswalk_id: MapId, t: f64) -> bool {
        self.signals.iter().any(|p| p.walk_allowed(crosswalk_id, t))
    }

    /// Every signalised connector's light at time `t`, in connector-id order (what a frame records).
    pub fn traffic_lights(&self, t: f64) -> Vec<TrafficLightStatus> {
        let mut v: Vec<TrafficLightStatus> = self
            .signals
            .iter()
            .flat_map(|p| {
                p.phases.iter().flat_map(|ph| ph.green_connectors.iter()).filter_map(move |&id| {
                    p.state(id, t).map(|state| TrafficLightStatus { lane_connector_id: id, state })
                })
            })
            .collect();
        v.sort_by_key(|s| s.lane_connector_id);
        v
    }

    /// Connectors that conflict with `connector_id`.
    pub fn conflicts_of(&self, connector_id: MapId) -> impl Iterator<Item = &ConnectorConflict> + '_ {
        self.conflicts.iter().filter(move |c| c.a == connector_id || c.b == connector_id)
    }

    /// The right-of-way rank of a connector (see [`GeneratedMap::priorities`]).
    pub fn priority(&self, connector_id: MapId) -> Option<u8> {
        self.priorities.get(&connector_id).copied()
    }
}

/// The priority rank of a turn type.
pub(crate) fn turn_priority(t: TurnType) -> u8 {
    match t {
        TurnType::Straight | TurnType::Right => 2,
        TurnType::Left => 1,
    }
}

/// Generates one map named `name`. The result depends only on `cfg` and the rng state (same seed, same bytes).
///
/// `cfg` must be valid ([`MapConfig::validate`]); an invalid one is refused with the validation error.
pub fn generate_map(cfg: &MapConfig, name: &str, rng: &mut ChaCha8Rng) -> Result<GeneratedMap, MapConfigError> {
    cfg.validate()?;
    let layout = layout::draw(cfg, rng);
    Ok(build::build(cfg, name, &layout, rng))
}
