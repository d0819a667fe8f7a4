//! Shared preprocessing of one metric cache (built once, used by every proposal): the drivable map as an
//! R-tree (PDMS.md §4.1) and the per-step observation of agent boxes and red-light polygons.

use crate::box_shape::{corner_bounds, BoxShape};
use crate::cache::{AgentType, MapObjectType, MetricCache};
use crate::prepared_polygon::PreparedPolygon;
use crate::state::State;
use drivestack_scene::geom::{OrientedBox, Point2, Polygon, PolygonIndex, Pose2};
use drivestack_scene::PACIFICA;
use std::collections::BTreeSet;

/// Which observation a metric version uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    /// navsim v1.1: 51 steps, no traffic lights, no initial-overlap removal.
    V1,
    /// navsim main: 41 steps, red lights of on-route lane connectors, log replay drops tracks overlapping the
    /// ego at t = 0.
    V2,
}

fn ring(points: &[[f64; 2]]) -> Vec<Point2> {
    let mut r: Vec<Point2> = points.iter().map(|p| Point2::new(p[0], p[1])).collect();
    if r.len() > 1 && r.first() == r.last() {
        r.pop();
    }
    r
}

/// The polygon of a map object (open ring, holes kept).
pub fn map_polygon(m: &crate::cache::MapObject) -> Polygon {
    Polygon::with_holes(ring(&m.polygon), m.holes.iter().flatten().map(|h| ring(h)).collect())
}

/// The drivable-area map (`PDMDrivableMap`) with the derived per-polygon flags the ego-area test needs.
#[derive(Debug, Clone)]
pub struct DrivableMap {
    index: PolygonIndex<u32>,
    /// The polygons again, by key, prepared for point queries.
    prepared: Vec<PreparedPolygon>,
    kinds: Vec<MapObjectType>,
    on_route: Vec<bool>,
}

impl DrivableMap {
    pub fn new(cache: &MetricCache) -> Self {
        Self::from_parts(&cache.map, &cache.route_lane_ids)
    }

    /// The map of `objects` with the lanes of `route_lane_ids` on route.
    pub fn from_parts(objects: &[crate::cache::MapObject], route_lane_ids: &[String]) -> Self {
        let route: BTreeSet<&str> = route_lane_ids.iter().map(String::as_str).collect();
        let polygons: Vec<Polygon> = objects.iter().map(map_polygon).collect();
        let prepared = polygons.iter().map(PreparedPolygon::new).collect();
        Self {
            index: PolygonIndex::new(polygons.into_iter().enumerate().map(|(i, p)| (i as u32, p))),
            prepared,
            kinds: objects.iter().map(|m| m.kind).collect(),
            on_route: objects.iter().map(|m| m.kind.is_lane() && route.contains(m.token.as_str())).collect(),
        }
    }

    /// Whether `p` lies strictly inside an INTERSECTION polygon (`is_in_layer`, predicate "within").
    pub fn in_intersection(&self, p: Point2) -> bool {
        self.index.in_bounds(p, p).any(|o| {
            let k = o.key as usize;
            self.kinds[k] == MapObjectType::Intersection && self.prepared[k].contains(p)
        })
    }

    /// Ego areas of one footprint (§4.2) plus the centre- and rear-axle-in-intersection flags. The map is
    /// queried once with the footprint's bounds (every tested point lies inside them), then each point is
    /// tested against those candidates only, in one pass (every flag is an order-independent any / all).
    pub fn ego_area(&self, corners: &[Point2; 4], center: Point2, rear_axle: Point2) -> EgoArea {
        let mut lo = corners[0];
        let mut hi = corners[0];
        for p in &corners[1..] {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        let mut multiple_lane_keys = 0usize;
        let mut some_lane_has_all = false;
        let mut corner_drivable = [false; 4];
        let mut oncoming = true;
        let mut center_in_intersection = false;
        let mut rear_axle_in_intersection = false;
        for o in self.index.in_bounds(lo, hi) {
            let k = o.key as usize;
            let kind = self.kinds[k];
            let poly = &self.prepared[k];
            // Tests whose outcome can no longer change a flag are skipped: once one lane holds all four corners
            // "multiple lanes" is false whatever the other lanes hold, and a corner found on a drivable polygon
            // stays drivable. (Lane kinds are never drivable kinds.)
            if kind.is_lane() {
                if !some_lane_has_all {
                    let mut mask = 0u8;
                    for (c, &p) in corners.iter().enumerate() {
                        if poly.contains(p) {
                            mask |= 1 << c;
                        }
                    }
                    if mask != 0 {
                        multiple_lane_keys += 1;
                        some_lane_has_all |= mask == 0b1111;
                    }
                }
            } else if kind.is_drivable() {
                for (c, &p) in corners.iter().enumerate() {
                    if !corner_drivable[c] && poly.contains(p) {
                        corner_drivable[c] = true;
                    }
                }
            }
            if self.on_route[k] && oncoming && poly.contains(center) {
                oncoming = false;
            }
            if kind == MapObjectType::Intersection {
                center_in_intersection |= poly.contains(center);
                rear_axle_in_intersection |= poly.contains(rear_axle);
            }
        }
        EgoArea {
            multiple_lanes: multiple_lane_keys > 1 && !some_lane_has_all,
            non_drivable: corner_drivable.iter().any(|&d| !d),
            oncoming,
            center_in_intersection,
            rear_axle_in_intersection,
        }
    }
}

/// Ego areas of one proposal at one step (`EgoAreaIndex`) and the centre-in-intersection flag of DDC/LK.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EgoArea {
    pub multiple_lanes: bool,
    pub non_drivable: bool,
    pub oncoming: bool,
    pub center_in_intersection: bool,
    /// TTC's intersection test uses the rear axle (§4.8).
    pub rear_axle_in_intersection: bool,
}

/// One object of the observation at one step.
#[derive(Debug, Clone)]
pub struct ObsObject {
    /// Index into [`Observation::tracks`] (agents) or `u32::MAX` for a red light.
    pub track: u32,
    pub polygon: Polygon,
    /// The agent's box (None for a red light).
    pub bbox: Option<OrientedBox>,
    /// The box's corners and axes (None for a red light).
    shape: Option<BoxShape>,
    /// A red light's polygon prepared for point queries (None for a box).
    prepared: Option<Box<PreparedPolygon>>,
    lo: Point2,
    hi: Point2,
}

impl ObsObject {
    /// An agent box of track `track`.
    pub fn agent(track: u32, bbox: OrientedBox) -> Self {
        let shape = BoxShape::new(&bbox);
        let polygon = Polygon::new(shape.corners.to_vec());
        Self { track, polygon, bbox: Some(bbox), shape: Some(shape), prepared: None, lo: shape.lo, hi: shape.hi }
    }
    /// A red-light polygon.
    pub fn red_light(polygon: Polygon) -> Self {
        let (lo, hi) = polygon.bounds();
        let prepared = Some(Box::new(PreparedPolygon::new(&polygon)));
        Self { track: u32::MAX, polygon, bbox: None, shape: None, prepared, lo, hi }
    }
    pub fn is_red_light(&self) -> bool {
        self.track == u32::MAX
    }
    /// Centroid of the polygon at this step.
    pub fn centroid(&self) -> Point2 {
        match &self.bbox {
            Some(b) => b.center.position(),
            None => self.polygon.centroid(),
        }
    }
    /// shapely `intersects` with an ego footprint box (touching counts).
    pub fn intersects(&self, ego: &OrientedBox, ego_lo: Point2, ego_hi: Point2) -> bool {
        self.overlaps_bounds(ego_lo, ego_hi) && self.touches(&BoxShape::new(ego))
    }
    /// Whether the object's bounds meet [lo, hi] (the cheap first test of [`ObsObject::intersects`]).
    pub fn overlaps_bounds(&self, lo: Point2, hi: Point2) -> bool {
        !(hi.x < self.lo.x || self.hi.x < lo.x || hi.y < self.lo.y || self.hi.y < lo.y)
    }
    /// The exact test of [`ObsObject::intersects`] after the bounds test: separating axes for an agent box,
    /// polygon intersection for a red light.
    ///
    /// `Polygon::intersects` is a disjunction — bounds meet, and some pair of edges meets or one polygon covers
    /// the other's first vertex — so its terms may be tried in any order: the cheapest for a red light the ego
    /// drives through, the light's polygon covering the ego's first corner, goes first.
    pub fn touches(&self, ego: &BoxShape) -> bool {
        match (&self.shape, &self.prepared) {
            (Some(s), _) => s.intersects(ego),
            (None, Some(p)) if self.overlaps_bounds(ego.lo, ego.hi) && p.covers(ego.corners[0]) => true,
            (None, _) => self.polygon.intersects(&Polygon::new(ego.corners.to_vec())),
        }
    }
}

/// What the scorer knows of a track: its first appearance (`unique_objects`).
#[derive(Debug, Clone)]
pub struct TrackInfo {
    pub token: String,
    pub kind: AgentType,
    /// Not an agent (static object) or |velocity| ≤ 0.05 m/s at the first appearance.
    pub stopped: bool,
}

/// The per-step observation (`PDMObservation` after the traffic-agent policy).
#[derive(Debug, Clone)]
pub struct Observation {
    pub steps: Vec<Vec<ObsObject>>,
    pub tracks: Vec<TrackInfo>,
    /// Tracks removed because their box overlaps the ego footprint at t = 0 (v2 log replay).
    pub dropped: Vec<String>,
}

/// Bounds of a box (via its corners).
pub fn box_bounds(b: &OrientedBox) -> (Point2, Point2) {
    corner_bounds(&b.corners())
}

/// The ego footprint box of a rear-axle state.
pub fn ego_box(s: &State) -> OrientedBox {
    PACIFICA.footprint(Pose2::new(s[0], s[1], s[2]))
}

/// [`ego_box`] and its [`BoxShape`], the heading's unit vector computed once for both (the values are those
/// of `PACIFICA.footprint` and `BoxShape::new`).
pub fn ego_footprint(s: &State) -> (OrientedBox, BoxShape) {
    let u = Point2::from_angle(s[2]);
    let d = PACIFICA.rear_axle_to_center();
    let center = Point2::new(s[0] + d * u.x, s[1] + d * u.y);
    let (length, width) = (PACIFICA.length(), PACIFICA.width);
    let bbox = OrientedBox::new(Pose2::new(center.x, center.y, s[2]), length, width);
    (bbox, BoxShape::with_direction(center, u, length, width))
}

impl Observation {
    /// The observation of `version` from the cache's agents (and, for v2, its traffic lights).
    pub fn new(cache: &MetricCache, version: Version, initial: &State) -> Self {
        let mut obs = Self::from_agents(&cache.agents, version, initial);
        if version == Version::V2 {
            obs.add_red_lights(cache);
        }
        obs
    }

    /// Agent boxes only (v1 has no traffic lights).
    pub fn from_agents(agents: &[crate::cache::AgentTrack], version: Version, initial: &State) -> Self {
        let n_steps = match version {
            Version::V1 => crate::cache::V1_STEPS,
            Version::V2 => crate::cache::V2_STEPS,
        };
        let ego0 = ego_box(initial);
        let mut dropped = Vec::new();
        let mut tracks = Vec::new();
        let mut steps: Vec<Vec<ObsObject>> = vec![Vec::new(); n_steps];
        for a in agents {
            let boxes: Vec<Option<OrientedBox>> = (0..n_steps)
                .map(|t| {
                    a.states
                        .get(t)
                        .copied()
                        .flatten()
                        .map(|s| OrientedBox::new(Pose2::new(s[0], s[1], s[2]), a.length, a.width))
                })
                .collect();
            if version == Version::V2 && boxes[0].is_some_and(|b| b.intersects(&ego0)) {
                dropped.push(a.token.clone());
                continue;
            }
            let Some(first) = a.states.iter().take(n_steps).flatten().next() else { continue };
            let speed = first[3].hypot(first[4]);
            let ti = tracks.len() as u32;
            tracks.push(TrackInfo {
                token: a.token.clone(),
                kind: a.kind,
                stopped: !a.kind.is_agent() || speed <= 0.05,
            });
            for (t, b) in boxes.into_iter().enumerate() {
                if let Some(b) = b {
                    steps[t].push(ObsObject::agent(ti, b));
                }
            }
        }
        Self { steps, tracks, dropped }
    }

    /// Red lights of on-route lane connectors as per-step obstacles (`red_light_<id>`, v2).
    fn add_red_lights(&mut self, cache: &MetricCache) {
        {
            let steps = &mut self.steps;
            let route: BTreeSet<&str> = cache.route_lane_ids.iter().map(String::as_str).collect();
            for l in &cache.traffic_lights {
                if !route.contains(l.lane_connector_id.as_str()) {
                    continue;
                }
                let poly = match &l.polygon {
                    Some(p) => Some(Polygon::new(ring(p))),
                    None => cache.map.iter().find(|m| m.token == l.lane_connector_id).map(|m| {
                        Polygon::with_holes(ring(&m.polygon), m.holes.iter().flatten().map(|h| ring(h)).collect())
                    }),
                };
                // An on-route light whose connector is not in the map has no polygon: nothing to run.
                let Some(poly) = poly else { continue };
                for (t, step) in steps.iter_mut().enumerate() {
                    if l.red.at(t) {
                        step.push(ObsObject::red_light(poly.clone()));
                    }
                }
            }
        }
    }
}
