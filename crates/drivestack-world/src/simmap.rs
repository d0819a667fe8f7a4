//! The map as the simulation sees it: the lane graph as drivable pieces (lanes and lane connectors) with
//! successors, neighbours, speed limits and bounding boxes; conflicts between lane connectors; signal plans;
//! crosswalks with their walking paths; sidewalks and the spots where parked cars and static objects stand.

use drivestack_scene::geom::normalize_angle;
use drivestack_scene::map::{LaneLike, TurnType};
use drivestack_scene::{LightState, Map, MapId, MapLayers, Point2, Polygon, Polyline, Pose2};
use std::collections::BTreeMap;

/// Traffic-signal timing of a map: what a connector's light shows and whether pedestrians may walk.
pub trait SignalTiming: Send + Sync {
    /// The light of a lane connector at time `t` (seconds since the start of the simulation); `None` for a
    /// connector without a light.
    fn light(&self, connector: MapId, t: f64) -> Option<LightState>;
    /// Whether a lane connector has a light at all.
    fn is_signalized(&self, connector: MapId) -> bool;
    /// Whether pedestrians may start crossing a crosswalk at time `t`.
    fn walk_allowed(&self, crosswalk: MapId, t: f64) -> bool;
}

/// Everything the simulation needs from a map generator.
pub struct MapInput {
    pub layers: MapLayers,
    pub signals: Box<dyn SignalTiming>,
    /// Walking path across each crosswalk (crosswalk id, path from one curb to the other; the simulation continues it
    /// onto the sidewalks).
    pub crosswalk_paths: Vec<(MapId, Polyline)>,
    /// Walking paths along the sidewalks.
    pub sidewalks: Vec<Polyline>,
    /// Box-centre poses where parked cars may stand (off every vehicle path).
    pub parking_spots: Vec<Pose2>,
    /// Box-centre poses for cones, barriers and other static objects (off every vehicle path).
    pub shoulder_spots: Vec<Pose2>,
    /// Connector pairs the generator knows to conflict (added to those found from the geometry).
    pub conflicts: Vec<(MapId, MapId)>,
}

/// A lane or lane connector, prepared for driving along it.
#[derive(Debug, Clone)]
pub struct Piece {
    pub id: MapId,
    /// Lane connector (else lane).
    pub is_connector: bool,
    pub baseline: Polyline,
    pub length: f64,
    /// Pieces that continue this one.
    pub next: Vec<MapId>,
    /// Pieces that lead into this one.
    pub prev: Vec<MapId>,
    /// Same-direction neighbour lanes (lanes only).
    pub left: Option<MapId>,
    pub right: Option<MapId>,
    /// Roadblock or roadblock connector.
    pub block: MapId,
    /// The turn of a connector.
    pub turn: Option<TurnType>,
    /// Speed limit, lowered where the curvature asks for it (lateral acceleration ≤ 2 m/s²).
    pub v_max: f64,
    /// Smallest radius of curvature of the baseline (infinite when straight).
    pub min_radius: f64,
    /// +1 when the piece turns left overall, −1 right, 0 (nearly) straight.
    pub curve_sign: f64,
    /// Bounding box of the baseline.
    pub lo: Point2,
    pub hi: Point2,
    /// Crosswalks the baseline passes: (index into [`SimMap::crosswalks`], station in, station out).
    pub crosswalks: Vec<(usize, f64, f64)>,
}

/// A crosswalk with its walking path.
#[derive(Debug, Clone)]
pub struct Crosswalk {
    pub id: MapId,
    pub polygon: Polygon,
    pub path: Polyline,
}

/// How far a walking path reaches past each curb onto the sidewalk, metres: walkers wait there, not on the
/// curb's edge, where a car turning on the rightmost lane passes a hand's breadth away (and its corridor check
/// made the ego stop dead beside a walker who was only waiting).
const CURB_SETBACK: f64 = 1.0;

/// A curb-to-curb walking path continued [`CURB_SETBACK`] onto both sidewalks.
fn onto_sidewalks(path: &Polyline) -> Polyline {
    let pts = path.points();
    if pts.len() < 2 || path.length() < 1e-6 {
        return path.clone();
    }
    let first = path.interpolate(0.0);
    let last = path.interpolate(path.length());
    let mut out = Vec::with_capacity(pts.len() + 2);
    out.push(first.position() - first.direction() * CURB_SETBACK);
    out.extend_from_slice(pts);
    out.push(last.position() + last.direction() * CURB_SETBACK);
    Polyline::new(out)
}

/// The simulation's map.
pub struct SimMap {
    pub map: Map,
    pieces: Vec<Piece>,
    index: BTreeMap<MapId, usize>,
    conflicts: BTreeMap<MapId, Vec<MapId>>,
    near_ego: BTreeMap<MapId, Vec<MapId>>,
    /// (ego connector, conflicting connector) → where the conflict zone ends on the conflicting one.
    zone_ends: BTreeMap<(MapId, MapId), f64>,
    /// (ego connector, conflicting connector) → where the conflict zone begins on the conflicting one.
    zone_starts: BTreeMap<(MapId, MapId), f64>,
    /// (ego connector, conflicting connector) → where the conflicting one first comes within
    /// [`FOOTPRINT_CLEARANCE`] of the ego connector (None: it never does).
    clearance_starts: BTreeMap<(MapId, MapId), Option<f64>>,
    signals: Box<dyn SignalTiming>,
    signalized: Vec<MapId>,
    pub crosswalks: Vec<Crosswalk>,
    pub sidewalks: Vec<Polyline>,
    pub parking_spots: Vec<Pose2>,
    pub shoulder_spots: Vec<Pose2>,
    /// Lanes without incoming connectors: where traffic enters the map.
    pub entries: Vec<MapId>,
}

/// Largest lateral acceleration the speed limit allows in curves, m/s².
const LATERAL_ACCEL: f64 = 2.0;
/// Connectors whose baselines come closer than this conflict (a vehicle's width plus a margin).
const CONFLICT_DISTANCE: f64 = 3.2;
/// The ego keeps a wider berth: connectors of other movements whose baselines come within this distance of its
/// own conflict with it (its front corners swing out in turns).
pub(crate) const EGO_CONFLICT_DISTANCE: f64 = 4.5;
/// Distance between two lanes' baselines below which vehicles on them come close (m): two half widths of about
/// 1 m and a metre to spare. Where a permissive left first comes this near an oncoming lane is where a driver
/// pulled into the intersection waits.
pub(crate) const FOOTPRINT_CLEARANCE: f64 = 3.0;

impl SimMap {
    pub fn new(input: MapInput) -> Self {
        let map = Map::new(input.layers);
        let mut pieces = Vec::new();
        let crosswalks: Vec<Crosswalk> = input
            .crosswalk_paths
            .into_iter()
            .filter_map(|(id, path)| {
                map.layers.crosswalks.iter().find(|c| c.id == id).map(|c| Crosswalk {
                    id,
                    polygon: c.polygon.clone(),
                    path: onto_sidewalks(&path),
                })
            })
            .collect();
        for lane in &map.layers.lanes {
            pieces.push(piece(&map, LaneLike::Lane(lane), &crosswalks));
        }
        for c in &map.layers.lane_connectors {
            pieces.push(piece(&map, LaneLike::Connector(c), &crosswalks));
        }
        let index: BTreeMap<MapId, usize> = pieces.iter().enumerate().map(|(i, p)| (p.id, i)).collect();
        // Predecessors.
        let mut prev: BTreeMap<MapId, Vec<MapId>> = BTreeMap::new();
        for p in &pieces {
            for n in &p.next {
                prev.entry(*n).or_default().push(p.id);
            }
        }
        for p in &mut pieces {
            p.prev = prev.remove(&p.id).unwrap_or_default();
        }
        let mut conflicts = connector_conflicts(&map, CONFLICT_DISTANCE, false);
        let near_ego = connector_conflicts(&map, EGO_CONFLICT_DISTANCE, true);
        for (a, b) in input.conflicts {
            if a != b && map.connector(a).is_some() && map.connector(b).is_some() {
                conflicts.entry(a).or_default().push(b);
                conflicts.entry(b).or_default().push(a);
            }
        }
        for v in conflicts.values_mut() {
            v.sort_unstable();
            v.dedup();
        }
        let mut signalized: Vec<MapId> =
            map.layers.lane_connectors.iter().filter(|c| input.signals.is_signalized(c.id)).map(|c| c.id).collect();
        signalized.sort_unstable();
        let entries = map.layers.lanes.iter().filter(|l| l.incoming_connectors.is_empty()).map(|l| l.id).collect();
        let piece = |id: &MapId| index.get(id).map(|&i| &pieces[i]);
        let mut zone_ends = BTreeMap::new();
        let mut zone_starts = BTreeMap::new();
        let mut clearance_starts = BTreeMap::new();
        for (c, others) in conflicts.iter().chain(near_ego.iter()) {
            for x in others {
                if let (Some(a), Some(b)) = (piece(c), piece(x)) {
                    zone_ends.insert((*c, *x), zone_end(a, b));
                    zone_starts.insert((*c, *x), zone_start(a, b));
                    clearance_starts.insert((*c, *x), first_near(a, b, FOOTPRINT_CLEARANCE));
                }
            }
        }
        Self {
            map,
            pieces,
            index,
            conflicts,
            near_ego,
            zone_ends,
            zone_starts,
            clearance_starts,
            signals: input.signals,
            signalized,
            crosswalks,
            sidewalks: input.sidewalks,
            parking_spots: input.parking_spots,
            shoulder_spots: input.shoulder_spots,
            entries,
        }
    }

    pub fn piece(&self, id: MapId) -> Option<&Piece> {
        self.index.get(&id).map(|&i| &self.pieces[i])
    }
    /// The piece of an id the simulation handed out itself.
    pub(crate) fn p(&self, id: MapId) -> &Piece {
        self.piece(id).expect("piece ids come from the map")
    }
    pub fn pieces(&self) -> &[Piece] {
        &self.pieces
    }
    /// Lane connectors whose paths cross, merge or diverge with this one's.
    pub fn conflicts(&self, connector: MapId) -> &[MapId] {
        self.conflicts.get(&connector).map(|v| v.as_slice()).unwrap_or(&[])
    }
    /// Conflicts of a connector the ego drives on: [`SimMap::conflicts`] plus connectors of other movements
    /// whose baselines come within 4.5 m.
    pub fn ego_conflicts(&self, connector: MapId) -> impl Iterator<Item = MapId> + '_ {
        let near = self.near_ego.get(&connector).map(|v| v.as_slice()).unwrap_or(&[]);
        self.conflicts(connector).iter().chain(near.iter()).copied()
    }
    /// Where the conflict zone of ego connector `ego` with connector `other` ends on `other`: the last station
    /// whose baseline comes within [`EGO_CONFLICT_DISTANCE`] of `ego`'s (`other`'s end when the two end in the
    /// same lane or none comes that near). Computed once per conflicting pair when the map is built.
    pub(crate) fn conflict_zone_end(&self, ego: MapId, other: MapId) -> f64 {
        match self.zone_ends.get(&(ego, other)) {
            Some(end) => *end,
            None => zone_end(self.p(ego), self.p(other)),
        }
    }
    /// Where the conflict zone of ego connector `ego` with connector `other` begins on `other`: the first station
    /// whose baseline comes within [`EGO_CONFLICT_DISTANCE`] of `ego`'s (0 when none comes that near).
    pub(crate) fn conflict_zone_start(&self, ego: MapId, other: MapId) -> f64 {
        match self.zone_starts.get(&(ego, other)) {
            Some(start) => *start,
            None => zone_start(self.p(ego), self.p(other)),
        }
    }
    /// Where connector `other` first comes within [`FOOTPRINT_CLEARANCE`] of connector `ego`: the first station
    /// on `other` whose baseline point lies that near `ego`'s baseline (None: none does). Cached like
    /// [`SimMap::conflict_zone_end`].
    pub(crate) fn clearance_start(&self, ego: MapId, other: MapId) -> Option<f64> {
        match self.clearance_starts.get(&(ego, other)) {
            Some(start) => *start,
            None => first_near(self.p(ego), self.p(other), FOOTPRINT_CLEARANCE),
        }
    }
    /// The light of a connector at time `t` (None: no light).
    pub fn light(&self, connector: MapId, t: f64) -> Option<LightState> {
        self.signals.light(connector, t)
    }
    /// Whether pedestrians may start crossing at time `t`.
    pub fn walk_allowed(&self, crosswalk: MapId, t: f64) -> bool {
        self.signals.walk_allowed(crosswalk, t)
    }
    /// Seconds from `t` until the connector's light turns red (looking `horizon` seconds ahead; `horizon` when
    /// it stays non-red, 0 when red now).
    pub fn time_to_red(&self, connector: MapId, t: f64, horizon: f64) -> f64 {
        let mut dt = 0.0;
        while dt < horizon {
            if self.light(connector, t + dt) == Some(LightState::Red) {
                return dt;
            }
            dt += 0.1;
        }
        horizon
    }
    /// Signalized connectors, sorted by id.
    pub fn signalized(&self) -> &[MapId] {
        &self.signalized
    }
}

fn piece(map: &Map, ll: LaneLike<'_>, crosswalks: &[Crosswalk]) -> Piece {
    let baseline = ll.baseline().clone();
    let length = baseline.length();
    let (mut lo, mut hi) =
        (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in baseline.points() {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let limit = ll.speed_limit_mps().unwrap_or(11.0).clamp(2.0, 40.0);
    let radius = min_radius(&baseline);
    let turn_angle = normalize_angle(baseline.heading_at(length) - baseline.heading_at(0.0));
    let curve_sign = if turn_angle.abs() > 0.3 { turn_angle.signum() } else { 0.0 };
    let v_max = limit.min((LATERAL_ACCEL * radius).sqrt()).max(3.0);
    let mut cws = Vec::new();
    for (i, cw) in crosswalks.iter().enumerate() {
        let mut inside: Option<(f64, f64)> = None;
        let mut s = 0.0;
        while s <= length {
            if cw.polygon.covers(baseline.interpolate(s).position()) {
                inside = Some(inside.map_or((s, s), |(a, _)| (a, s)));
            }
            s += 0.25;
        }
        if let Some((a, b)) = inside {
            cws.push((i, a, b));
        }
    }
    match ll {
        LaneLike::Lane(l) => Piece {
            id: l.id,
            is_connector: false,
            baseline,
            length,
            next: l.outgoing_connectors.clone(),
            prev: Vec::new(),
            left: l.left_neighbor,
            right: l.right_neighbor,
            block: l.roadblock_id,
            turn: None,
            v_max,
            min_radius: radius,
            curve_sign,
            lo,
            hi,
            crosswalks: cws,
        },
        LaneLike::Connector(c) => Piece {
            id: c.id,
            is_connector: true,
            baseline,
            length,
            next: if map.lane(c.to_lane).is_some() { vec![c.to_lane] } else { Vec::new() },
            prev: Vec::new(),
            left: None,
            right: None,
            block: c.roadblock_connector_id,
            turn: Some(c.turn),
            v_max,
            min_radius: radius,
            curve_sign,
            lo,
            hi,
            crosswalks: cws,
        },
    }
}

/// Smallest radius of curvature along a polyline, measured over chords of about 3 m.
fn min_radius(line: &Polyline) -> f64 {
    let len = line.length();
    let mut r = f64::INFINITY;
    let mut s = 0.0;
    while s + 3.0 <= len {
        let h0 = line.interpolate(s).heading;
        let h1 = line.interpolate(s + 3.0).heading;
        let dh = normalize_angle(h1 - h0).abs();
        if dh > 1e-6 {
            r = r.min(3.0 / dh);
        }
        s += 1.0;
    }
    r
}

fn connector_conflicts(map: &Map, distance: f64, skip_same_block: bool) -> BTreeMap<MapId, Vec<MapId>> {
    let cs = &map.layers.lane_connectors;
    let samples: Vec<Vec<Point2>> = cs.iter().map(|c| c.baseline.resample(0.5).points().to_vec()).collect();
    let bounds: Vec<(Point2, Point2)> = samples
        .iter()
        .map(|pts| {
            pts.iter().fold(
                (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY)),
                |(lo, hi), p| (Point2::new(lo.x.min(p.x), lo.y.min(p.y)), Point2::new(hi.x.max(p.x), hi.y.max(p.y))),
            )
        })
        .collect();
    let mut out: BTreeMap<MapId, Vec<MapId>> = BTreeMap::new();
    for i in 0..cs.len() {
        for j in (i + 1)..cs.len() {
            let (a, b) = (&cs[i], &cs[j]);
            let near_boxes = bounds[i].0.x - distance <= bounds[j].1.x
                && bounds[j].0.x - distance <= bounds[i].1.x
                && bounds[i].0.y - distance <= bounds[j].1.y
                && bounds[j].0.y - distance <= bounds[i].1.y;
            if !near_boxes {
                continue;
            }
            // Connectors from one lane only diverge: their vehicles are ordered in that lane and follow each
            // other, so they need no mutual exclusion (and excluding them avoids a follower blocking its leader).
            if a.from_lane == b.from_lane || (skip_same_block && a.roadblock_connector_id == b.roadblock_connector_id) {
                continue;
            }
            let conflict = a.to_lane == b.to_lane
                || samples[i].iter().any(|p| {
                    let q = b.baseline.project(*p);
                    q.point.distance(*p) < distance
                });
            if conflict {
                out.entry(a.id).or_default().push(b.id);
                out.entry(b.id).or_default().push(a.id);
            }
        }
    }
    for v in out.values_mut() {
        v.sort_unstable();
    }
    out
}

/// Stations every half metre along `other` (both ends included), in order.
fn zone_stations(other: &Piece) -> impl DoubleEndedIterator<Item = f64> + '_ {
    let samples = (other.length / 0.5).ceil().max(1.0) as usize;
    (0..=samples).map(move |i| other.length * i as f64 / samples as f64)
}

/// Whether `other`'s baseline at station `st` comes within `distance` of `ego`'s.
fn near_baseline(ego: &Piece, other: &Piece, st: f64, distance: f64) -> bool {
    let p = other.baseline.interpolate(st).position();
    ego.baseline.project(p).point.distance(p) < distance
}

/// The first station (sampled every half metre) of `other` whose baseline comes within `distance` of `ego`'s.
fn first_near(ego: &Piece, other: &Piece, distance: f64) -> Option<f64> {
    zone_stations(other).find(|st| near_baseline(ego, other, *st, distance))
}

/// See [`SimMap::conflict_zone_end`] (sampled every half metre along `other`, its end included).
fn zone_end(ego: &Piece, other: &Piece) -> f64 {
    if ego.next.iter().any(|n| other.next.contains(n)) {
        return other.length;
    }
    zone_stations(other).rev().find(|st| near_baseline(ego, other, *st, EGO_CONFLICT_DISTANCE)).unwrap_or(other.length)
}

/// See [`SimMap::conflict_zone_start`] (sampled every half metre along `other`).
fn zone_start(ego: &Piece, other: &Piece) -> f64 {
    first_near(ego, other, EGO_CONFLICT_DISTANCE).unwrap_or(0.0)
}

/// A point projected onto a piece: station along it (extrapolated before its start and after its end along the
/// end headings) and signed lateral offset.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OnPiece {
    pub station: f64,
    pub lateral: f64,
    pub heading: f64,
}

/// Projects `p` onto a piece's baseline; the station runs past both ends along the end tangents.
pub(crate) fn project(piece: &Piece, p: Point2) -> OnPiece {
    let q = coarse_to_fine(&piece.baseline, p);
    let end_tol = 1e-9;
    if q.station <= end_tol || q.station >= piece.length - end_tol {
        let at_start = q.station <= end_tol;
        let pose = if at_start { piece.baseline.interpolate(0.0) } else { piece.baseline.interpolate(piece.length) };
        let rel = pose.inverse_transform_point(p);
        let base = if at_start { 0.0 } else { piece.length };
        return OnPiece { station: base + rel.x, lateral: rel.y, heading: pose.heading };
    }
    OnPiece { station: q.station, lateral: q.lateral, heading: q.heading }
}

/// Pose on a piece at station `s` with a smooth heading (the chord over ±1 m), extrapolated past both ends.
pub(crate) fn pose_on(piece: &Piece, s: f64) -> Pose2 {
    let len = piece.length;
    if s < 0.0 || s > len {
        let end = if s < 0.0 { 0.0 } else { len };
        let h = smooth_heading(piece, end);
        let p = piece.baseline.interpolate(end).position();
        let d = s - end;
        return Pose2::new(p.x + d * h.cos(), p.y + d * h.sin(), h);
    }
    let p = piece.baseline.interpolate(s).position();
    Pose2::new(p.x, p.y, smooth_heading(piece, s))
}

fn smooth_heading(piece: &Piece, s: f64) -> f64 {
    let a = piece.baseline.interpolate((s - 1.0).max(0.0)).position();
    let b = piece.baseline.interpolate((s + 1.0).min(piece.length)).position();
    if a.distance(b) < 1e-9 {
        piece.baseline.heading_at(s)
    } else {
        (b - a).angle()
    }
}

/// Pose along a path of pieces at station `s` of the first piece (may run into later pieces), shifted left by
/// `lat`.
pub(crate) fn path_pose(map: &SimMap, path: &[MapId], s: f64, lat: f64) -> Pose2 {
    let mut s = s;
    for (k, id) in path.iter().enumerate() {
        let p = map.p(*id);
        if s <= p.length || k + 1 == path.len() {
            let pose = pose_on(p, s);
            let n = pose.direction().perp();
            return Pose2::new(pose.x + n.x * lat, pose.y + n.y * lat, pose.heading);
        }
        s -= p.length;
    }
    Pose2::IDENTITY
}

/// Length of a path from station `s` of its first piece to its end.
pub(crate) fn remaining(map: &SimMap, path: &[MapId], s: f64) -> f64 {
    path.iter().map(|id| map.p(*id).length).sum::<f64>() - s
}

/// How far a body's corners leave a piece's baseline on the outside of its tightest turn: `reach² / (2R)`
/// (at most 2 m) for a body reaching `reach` metres ahead of (or around) its reference point. Returns (extra
/// on the left, extra on the right). Applied per piece, to bodies on the curve itself: widening a whole
/// corridor for a turn further along its path made movers see shoulder objects and sidewalk walkers beside a
/// straight lane as obstacles, and stop behind them for good.
pub(crate) fn piece_off_tracking(p: &Piece, reach: f64) -> (f64, f64) {
    if p.curve_sign == 0.0 || !p.min_radius.is_finite() {
        return (0.0, 0.0);
    }
    let extra = (reach * reach / (2.0 * p.min_radius.max(1.0))).min(2.0);
    // The outside of a left turn is its right side.
    if p.curve_sign > 0.0 {
        (0.0, extra)
    } else {
        (extra, 0.0)
    }
}

/// Vertex stride of the coarse pass of [`coarse_to_fine`].
const COARSE_STRIDE: usize = 8;

/// The projection of `p` onto a long polyline in two passes: the nearest of every 8th vertex, then the exact
/// projection onto the segments around it. Lane baselines have a vertex per metre, so this is many times
/// faster than a full scan; it gives the full scan's answer unless the polyline comes back within a few metres
/// of itself, which lanes and connectors do not.
pub(crate) fn coarse_to_fine(line: &Polyline, p: Point2) -> drivestack_scene::geom::PolylineProjection {
    let pts = line.points();
    let n = pts.len();
    if n <= 4 * COARSE_STRIDE {
        return line.project(p);
    }
    let mut best = (f64::INFINITY, 0usize);
    let mut i = 0;
    while i < n {
        let d = crate::motion::dist2(pts[i], p);
        if d < best.0 {
            best = (d, i);
        }
        i += COARSE_STRIDE;
    }
    let d = crate::motion::dist2(pts[n - 1], p);
    if d < best.0 {
        best = (d, n - 1);
    }
    let first = best.1.saturating_sub(2 * COARSE_STRIDE);
    let last = (best.1 + 2 * COARSE_STRIDE).min(n - 1);
    line.project_in(p, first, last)
}
