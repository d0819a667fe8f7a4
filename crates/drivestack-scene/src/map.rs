//! Map layers in nuPlan's semantics (roadblocks, lanes, lane connectors, intersections, stop lines, crosswalks,
//! walkways, carpark areas, boundaries) with the lane graph that routing and the scorer need.
//!
//! Ids are nuPlan-style integers, unique across all layers of one map.

use crate::geom::{Point2, Polygon, PolygonIndex, Polyline};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A map object id (nuPlan's GPKG `fid`, compared as an integer).
pub type MapId = u64;

/// Turn type of a lane connector (nuPlan's `turn_type_fid`: 0 straight, 1 left, 2 right).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnType {
    Straight,
    Left,
    Right,
}

/// A lane inside a roadblock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    pub id: MapId,
    pub roadblock_id: MapId,
    /// 0 = leftmost lane of its roadblock.
    pub index: u32,
    pub polygon: Polygon,
    /// Centre line in driving direction.
    pub baseline: Polyline,
    pub speed_limit_mps: Option<f64>,
    pub left_boundary_id: MapId,
    pub right_boundary_id: MapId,
    /// Neighbouring lanes of the same roadblock (same direction) to the left / right.
    pub left_neighbor: Option<MapId>,
    pub right_neighbor: Option<MapId>,
    /// Lane connectors that leave this lane's end.
    pub outgoing_connectors: Vec<MapId>,
    /// Lane connectors that arrive at this lane's start.
    pub incoming_connectors: Vec<MapId>,
}

/// A lane connector: a path through an intersection from the end of one lane to the start of another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneConnector {
    pub id: MapId,
    /// The roadblock connector holding it.
    pub roadblock_connector_id: MapId,
    /// Predecessor lane (nuPlan's `exit_lane_fid`).
    pub from_lane: MapId,
    /// Successor lane (nuPlan's `entry_lane_fid`).
    pub to_lane: MapId,
    pub turn: TurnType,
    pub polygon: Polygon,
    pub baseline: Polyline,
    pub speed_limit_mps: Option<f64>,
    pub intersection_id: Option<MapId>,
    /// Stop lines that guard its entry.
    pub stop_line_ids: Vec<MapId>,
}

/// A roadblock (nuPlan ROADBLOCK, GPKG `lane_groups_polygons`): a stretch of road holding parallel lanes of one
/// direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Roadblock {
    pub id: MapId,
    pub polygon: Polygon,
    /// Lanes from left to right.
    pub lane_ids: Vec<MapId>,
    /// Roadblock connectors arriving / leaving.
    pub incoming: Vec<MapId>,
    pub outgoing: Vec<MapId>,
}

/// A roadblock connector (nuPlan ROADBLOCK_CONNECTOR, GPKG `lane_group_connectors`): the lane connectors between
/// one pair of roadblocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadblockConnector {
    pub id: MapId,
    pub polygon: Polygon,
    pub from_roadblock: MapId,
    pub to_roadblock: MapId,
    pub intersection_id: Option<MapId>,
    pub lane_connector_ids: Vec<MapId>,
}

/// An intersection area.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intersection {
    pub id: MapId,
    pub polygon: Polygon,
    /// Whether traffic lights control it.
    pub signalized: bool,
}

/// Kind of a stop polygon (nuPlan's `stop_polygon_type_fid`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopLineKind {
    PedCrossing,
    StopSign,
    TrafficLight,
    TurnStop,
    Yield,
}

/// A stop polygon in front of lane connectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopLine {
    pub id: MapId,
    pub polygon: Polygon,
    pub kind: StopLineKind,
    pub lane_connector_ids: Vec<MapId>,
}

/// A polygon-only map object (crosswalks, walkways, carpark areas, generic drivable areas, road segments).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Area {
    pub id: MapId,
    pub polygon: Polygon,
}

/// Kind of a lane boundary line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryKind {
    /// Between lanes of one direction (dashed).
    LaneDivider,
    /// Between the two directions of a road (solid).
    Median,
    /// The road's edge (curb).
    RoadEdge,
}

/// A lane boundary line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Boundary {
    pub id: MapId,
    pub kind: BoundaryKind,
    pub line: Polyline,
}

/// All map layers of one map, in the scene's global frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MapLayers {
    pub name: String,
    pub roadblocks: Vec<Roadblock>,
    pub roadblock_connectors: Vec<RoadblockConnector>,
    pub lanes: Vec<Lane>,
    pub lane_connectors: Vec<LaneConnector>,
    pub intersections: Vec<Intersection>,
    pub stop_lines: Vec<StopLine>,
    pub crosswalks: Vec<Area>,
    pub walkways: Vec<Area>,
    pub carpark_areas: Vec<Area>,
    pub generic_drivable_areas: Vec<Area>,
    pub road_segments: Vec<Area>,
    pub boundaries: Vec<Boundary>,
}

/// A lane or a lane connector: the pieces a vehicle drives along.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LaneLike<'a> {
    Lane(&'a Lane),
    Connector(&'a LaneConnector),
}

impl LaneLike<'_> {
    pub fn id(&self) -> MapId {
        match self {
            LaneLike::Lane(l) => l.id,
            LaneLike::Connector(c) => c.id,
        }
    }
    pub fn baseline(&self) -> &Polyline {
        match self {
            LaneLike::Lane(l) => &l.baseline,
            LaneLike::Connector(c) => &c.baseline,
        }
    }
    pub fn polygon(&self) -> &Polygon {
        match self {
            LaneLike::Lane(l) => &l.polygon,
            LaneLike::Connector(c) => &c.polygon,
        }
    }
    pub fn speed_limit_mps(&self) -> Option<f64> {
        match self {
            LaneLike::Lane(l) => l.speed_limit_mps,
            LaneLike::Connector(c) => c.speed_limit_mps,
        }
    }
}

/// Kinds of drivable polygons (what NAVSIM's drivable-area map holds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DrivableKind {
    Roadblock,
    Lane,
    LaneConnector,
    Intersection,
    CarparkArea,
}

/// A map with id lookups and spatial indices, built once from [`MapLayers`].
#[derive(Debug, Clone)]
pub struct Map {
    pub layers: MapLayers,
    lanes: BTreeMap<MapId, usize>,
    connectors: BTreeMap<MapId, usize>,
    roadblocks: BTreeMap<MapId, usize>,
    roadblock_connectors: BTreeMap<MapId, usize>,
    drivable: PolygonIndex<(DrivableKind, MapId)>,
}

impl Map {
    pub fn new(layers: MapLayers) -> Self {
        let idx = |v: Vec<MapId>| v.into_iter().enumerate().map(|(i, id)| (id, i)).collect::<BTreeMap<_, _>>();
        let lanes = idx(layers.lanes.iter().map(|l| l.id).collect());
        let connectors = idx(layers.lane_connectors.iter().map(|l| l.id).collect());
        let roadblocks = idx(layers.roadblocks.iter().map(|l| l.id).collect());
        let roadblock_connectors = idx(layers.roadblock_connectors.iter().map(|l| l.id).collect());
        let mut items = Vec::new();
        items.extend(layers.roadblocks.iter().map(|r| ((DrivableKind::Roadblock, r.id), r.polygon.clone())));
        items.extend(layers.lanes.iter().map(|r| ((DrivableKind::Lane, r.id), r.polygon.clone())));
        items.extend(layers.lane_connectors.iter().map(|r| ((DrivableKind::LaneConnector, r.id), r.polygon.clone())));
        items.extend(layers.intersections.iter().map(|r| ((DrivableKind::Intersection, r.id), r.polygon.clone())));
        items.extend(layers.carpark_areas.iter().map(|r| ((DrivableKind::CarparkArea, r.id), r.polygon.clone())));
        Self { drivable: PolygonIndex::new(items), layers, lanes, connectors, roadblocks, roadblock_connectors }
    }

    pub fn lane(&self, id: MapId) -> Option<&Lane> {
        self.lanes.get(&id).map(|&i| &self.layers.lanes[i])
    }
    pub fn connector(&self, id: MapId) -> Option<&LaneConnector> {
        self.connectors.get(&id).map(|&i| &self.layers.lane_connectors[i])
    }
    pub fn roadblock(&self, id: MapId) -> Option<&Roadblock> {
        self.roadblocks.get(&id).map(|&i| &self.layers.roadblocks[i])
    }
    pub fn roadblock_connector(&self, id: MapId) -> Option<&RoadblockConnector> {
        self.roadblock_connectors.get(&id).map(|&i| &self.layers.roadblock_connectors[i])
    }
    /// A lane or a lane connector by id.
    pub fn lane_like(&self, id: MapId) -> Option<LaneLike<'_>> {
        self.lane(id).map(LaneLike::Lane).or_else(|| self.connector(id).map(LaneLike::Connector))
    }
    /// The roadblock or roadblock connector that holds a lane or lane connector.
    pub fn parent_block(&self, lane_like: MapId) -> Option<MapId> {
        self.lane(lane_like)
            .map(|l| l.roadblock_id)
            .or_else(|| self.connector(lane_like).map(|c| c.roadblock_connector_id))
    }

    /// The drivable-polygon index: roadblocks, lanes, lane connectors, intersections and carpark areas.
    pub fn drivable_index(&self) -> &PolygonIndex<(DrivableKind, MapId)> {
        &self.drivable
    }

    /// Whether a point lies strictly inside a roadblock, intersection or carpark area (NAVSIM's drivable area).
    pub fn is_drivable(&self, p: Point2) -> bool {
        self.drivable.containing(p).any(|o| {
            matches!(o.key.0, DrivableKind::Roadblock | DrivableKind::Intersection | DrivableKind::CarparkArea)
        })
    }

    /// The intersection whose polygon strictly contains `p`.
    pub fn intersection_at(&self, p: Point2) -> Option<MapId> {
        self.drivable.containing(p).find(|o| o.key.0 == DrivableKind::Intersection).map(|o| o.key.1)
    }

    /// Every map id, for uniqueness checks.
    pub fn all_ids(&self) -> Vec<MapId> {
        let l = &self.layers;
        let mut v: Vec<MapId> = Vec::new();
        v.extend(l.roadblocks.iter().map(|x| x.id));
        v.extend(l.roadblock_connectors.iter().map(|x| x.id));
        v.extend(l.lanes.iter().map(|x| x.id));
        v.extend(l.lane_connectors.iter().map(|x| x.id));
        v.extend(l.intersections.iter().map(|x| x.id));
        v.extend(l.stop_lines.iter().map(|x| x.id));
        for a in [&l.crosswalks, &l.walkways, &l.carpark_areas, &l.generic_drivable_areas, &l.road_segments] {
            v.extend(a.iter().map(|x| x.id));
        }
        v.extend(l.boundaries.iter().map(|x| x.id));
        v
    }
}
