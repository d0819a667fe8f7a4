//! The PDM-Closed expert: navsim's PDM-Closed planner (`drivestack_pdm::closed::plan`) driving the ego, inside
//! the rule-based expert's stop/go decisions.
//!
//! How the two combine, at every 10 Hz step:
//!
//! 1. **Rule layer** ([`RuleBasedExpert`] as a decision maker, never moving the ego itself): it follows the ego
//!    along its route's lane path, starts lane changes when the route needs one (with its gap check), and
//!    decides where the ego must stop: a red light, a yellow it cannot clear, a crossing connector that other
//!    traffic holds in its conflict zone, oncoming traffic before a permissive left, pedestrians in its path on a
//!    crosswalk (at the connector's entry, or before a crosswalk further along it). PDM-Closed alone does not
//!    yield at intersections; the rule layer does.
//! 2. **PDM-Closed plans within those decisions** every [`PdmClosedExpert::replan_every`] steps (default
//!    [`DEFAULT_REPLAN_EVERY`] = 0.5 s; at once when the stop connector, the red lights ahead, a crosswalk
//!    stop or a lane change come or go, and after the braking cap or the guard acted) from what the world
//!    knows now: the ego state (with the steering and yaw rate of the tracked plan), the drivable map within
//!    100 m, the route lanes, a centerline along the rule layer's
//!    lane path (shifted by the lane change under way, so a lane change is a smooth reference), the current
//!    boxes and velocities of every body within 100 m, and as red lights the connectors ahead that are red
//!    *plus the connector the rule layer stops before* (a virtual stop line); a crosswalk stop along a
//!    connector becomes a virtual barrier across the lane instead. The speed limit is the rule
//!    layer's desired speed, lowered ahead of curves so the ego can slow down at 1.5 m/s² before them.
//! 3. **Tracking**: the ego takes the next state of the chosen proposal as the scorer's LQR tracker + kinematic
//!    bicycle simulated it from the current state (so steering and acceleration stay continuous).
//! 4. **Braking cap**: when the rule layer's IDM (towards its stop point, or the nearest body in its corridor,
//!    which is wider than PDM-Closed's) brakes harder than the plan — a stop decision that came late, a vehicle
//!    cutting in, a parked car reaching into the lane — the ego brakes as the rule-based expert would
//!    (jerk-limited while comfortable, at most 8 m/s² in an emergency) along the planned path.
//! 5. **Guard**: the step never carries the front bumper past the rule layer's stop point or closer than
//!    0.5 m to the nearest body in its corridor; when it would, the step is shortened and the next step
//!    replans.
//!
//! When PDM-Closed cannot plan (no usable centerline), the rule-based expert drives that step.

use crate::ego::{Decision, EgoDriver, EgoState, RuleBasedExpert, WorldView, COMFORT_DECEL, MAX_DECEL};
use crate::motion::{smoothstep, Body};
use crate::simmap::{path_pose, remaining, SimMap};
use drivestack_pdm::cache::{MapObject, MapObjectType};
use drivestack_pdm::closed::{plan, PdmClosedConfig, PdmClosedInput, TrackedObject};
use drivestack_pdm::scene_cache::{agent_type, interior, MAP_RADIUS};
use drivestack_pdm::state::{idx, State};
use drivestack_scene::geom::{normalize_angle, simplify_polyline, simplify_ring, Polygon};
use drivestack_scene::{Map, MapId, Point2, Pose2, PACIFICA};
use std::collections::BTreeSet;

/// Metres of centerline behind the rear axle.
const CENTERLINE_BEHIND: f64 = 10.0;
/// Metres of centerline ahead of the rear axle (5 s at 15 m/s plus margin).
const CENTERLINE_AHEAD: f64 = 150.0;
/// Centerline vertex spacing (m).
const CENTERLINE_STEP: f64 = 1.0;
/// Deceleration assumed when lowering the speed limit ahead of a curve (m/s²).
const CURVE_DECEL: f64 = 1.5;
/// Steps between PDM-Closed runs by default (0.5 s at 10 Hz). PDM-Closed's tracked plan starts slowly: its LQR
/// follows a least-squares velocity profile that lags the IDM proposal over the first second, so an ego that
/// replans every step keeps repeating that first 0.1 s and accelerates at ~1 m/s² where the scorer's one-shot
/// reference reaches ~1.4 (from the 4 s distances of both). Measured on 20-log worlds (seed 11, every split
/// filtered, before the crosswalk and claim rules of the rule layer changed): the expert's EP 0.762 at
/// 1 step, 0.788 at 3, 0.808 at 5; a build allowing 10 and 20 steps gained nothing more (0.813, 0.815), and
/// at 10 the ego left the drivable area, hence the limit of 5. Emergencies do not wait for the next plan: the
/// braking cap and the guard act at every step.
pub const DEFAULT_REPLAN_EVERY: usize = 5;
/// How far beyond a crosswalk stop point the virtual stop box begins (m).
const STOP_BOX_AHEAD: f64 = 0.5;
/// Clearance the guard keeps to the nearest body in the corridor (m).
const GUARD_GAP: f64 = 0.5;
/// Douglas–Peucker tolerance for the centerline and the map polygons PDM-Closed gets (m). The generator samples
/// baselines and outlines every metre; on straight runs those vertices are collinear and only cost time in
/// PDM-Closed's corridor, distance and containment tests. 1 cm moves no boundary by more than 1 cm.
const SIMPLIFY_TOLERANCE: f64 = 0.01;

/// Map polygons that enter PDM-Closed's drivable map together, with the polygon that decides whether they are
/// within [`MAP_RADIUS`] of the ego centre (navsim's `PDMDrivableMap` selects lanes by their roadblock and lane
/// connectors by their roadblock connector).
struct Group {
    selector: Polygon,
    lo: Point2,
    hi: Point2,
    objects: Vec<MapObject>,
}

/// The drivable map of a [`Map`] for PDM-Closed, simplified once per expert (see [`SIMPLIFY_TOLERANCE`]), in
/// `PDMDrivableMap` order: roadblocks, their lanes, lane connectors, intersections, carparks.
struct DrivableCache {
    groups: Vec<Group>,
}

fn simplified(p: &Polygon) -> Polygon {
    Polygon::with_holes(
        simplify_ring(&p.exterior, SIMPLIFY_TOLERANCE),
        p.holes.iter().map(|h| simplify_ring(h, SIMPLIFY_TOLERANCE)).collect(),
    )
}

fn map_object(id: MapId, kind: MapObjectType, p: &Polygon) -> MapObject {
    let ring = |r: &[Point2]| r.iter().map(|q| [q.x, q.y]).collect::<Vec<_>>();
    MapObject {
        token: id.to_string(),
        kind,
        polygon: ring(&p.exterior),
        holes: if p.holes.is_empty() { None } else { Some(p.holes.iter().map(|h| ring(h)).collect()) },
    }
}

impl DrivableCache {
    fn new(map: &Map) -> Self {
        let l = &map.layers;
        let mut groups = Vec::new();
        let mut push = |selector: &Polygon, objects: Vec<MapObject>| {
            let selector = simplified(selector);
            let (lo, hi) = selector.bounds();
            groups.push(Group { selector, lo, hi, objects });
        };
        for r in &l.roadblocks {
            push(&r.polygon, vec![map_object(r.id, MapObjectType::Roadblock, &simplified(&r.polygon))]);
        }
        for r in &l.roadblocks {
            let lanes = r.lane_ids.iter().filter_map(|&id| map.lane(id));
            push(&r.polygon, lanes.map(|a| map_object(a.id, MapObjectType::Lane, &simplified(&a.polygon))).collect());
        }
        for c in &l.roadblock_connectors {
            let lcs = c.lane_connector_ids.iter().filter_map(|&id| map.connector(id));
            let objects =
                lcs.map(|a| map_object(a.id, MapObjectType::LaneConnector, &simplified(&a.polygon))).collect();
            push(&c.polygon, objects);
        }
        for a in &l.intersections {
            push(&a.polygon, vec![map_object(a.id, MapObjectType::Intersection, &simplified(&a.polygon))]);
        }
        for a in &l.carpark_areas {
            push(&a.polygon, vec![map_object(a.id, MapObjectType::CarparkArea, &simplified(&a.polygon))]);
        }
        Self { groups }
    }

    /// The objects whose selecting polygon lies within [`MAP_RADIUS`] of `center`.
    fn near(&self, center: Point2) -> Vec<MapObject> {
        let mut out = Vec::new();
        for g in &self.groups {
            let outside = (g.lo.x - center.x).max(center.x - g.hi.x).max(g.lo.y - center.y).max(center.y - g.hi.y);
            if outside > MAP_RADIUS || polygon_distance(center, &g.selector) > MAP_RADIUS {
                continue;
            }
            out.extend(g.objects.iter().cloned());
        }
        out
    }
}

/// Distance from `p` to a polygon (0 inside or on it).
fn polygon_distance(p: Point2, poly: &Polygon) -> f64 {
    if poly.covers(p) {
        return 0.0;
    }
    let r = &poly.exterior;
    let seg = |a: Point2, b: Point2| {
        let d = b - a;
        let len2 = d.dot(d);
        let t = if len2 > 0.0 { ((p - a).dot(d) / len2).clamp(0.0, 1.0) } else { 0.0 };
        p.distance(a + d * t)
    };
    (0..r.len()).map(|i| seg(r[i], r[(i + 1) % r.len()])).fold(f64::INFINITY, f64::min)
}

/// Counters of what the expert did (diagnostics and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PdmExpertStats {
    /// Steps driven by a PDM-Closed plan.
    pub planned_steps: u64,
    /// PDM-Closed runs.
    pub plans: u64,
    /// Steps the guard shortened.
    pub guarded_steps: u64,
    /// Steps braked harder than PDM-Closed's plan because the rule layer's IDM asked for it.
    pub capped_steps: u64,
    /// Steps the rule-based expert drove because PDM-Closed could not plan.
    pub fallback_steps: u64,
}

/// The PDM-Closed expert (see the module docs for how it combines with the rule layer).
pub struct PdmClosedExpert {
    rule: RuleBasedExpert,
    config: PdmClosedConfig,
    replan_every: usize,
    /// Simulated states of the chosen proposal (41, from the state it was planned at) and the steps taken.
    plan: Vec<State>,
    taken: usize,
    /// The stop connector, red connectors and crosswalk stop (the virtual stop box is there) the plan was made
    /// with.
    planned_for: (Option<MapId>, Vec<MapId>, bool),
    planned_lane_change: bool,
    /// The full 11-float state of the ego as last tracked (steering, yaw rate, …).
    state: Option<State>,
    stats: PdmExpertStats,
    /// Built on the first plan.
    drivable: Option<DrivableCache>,
}

impl PdmClosedExpert {
    /// `speed_factor` (clamped to [0.8, 1]) scales the speed limit, as for [`RuleBasedExpert::new`]; navsim's
    /// metric-cache PDM-Closed parameters; replanning every [`DEFAULT_REPLAN_EVERY`] steps.
    pub fn new(speed_factor: f64) -> Self {
        Self::with_config(speed_factor, PdmClosedConfig::default(), DEFAULT_REPLAN_EVERY)
    }

    /// With PDM-Closed parameters and a replanning interval of `replan_every` steps (clamped to 1 …= 5, i.e.
    /// 0.1 … 0.5 s at 10 Hz). Between replans the ego follows the last plan's simulated states.
    pub fn with_config(speed_factor: f64, config: PdmClosedConfig, replan_every: usize) -> Self {
        Self {
            rule: RuleBasedExpert::new(speed_factor),
            config,
            replan_every: replan_every.clamp(1, 5),
            plan: Vec::new(),
            taken: 0,
            planned_for: (None, Vec::new(), false),
            planned_lane_change: false,
            state: None,
            stats: PdmExpertStats::default(),
            drivable: None,
        }
    }

    /// Steps between PDM-Closed runs.
    pub fn replan_every(&self) -> usize {
        self.replan_every
    }

    /// What it did so far.
    pub fn stats(&self) -> PdmExpertStats {
        self.stats
    }

    /// The full state at the start of this step: the world's pose, speed and acceleration, with the steering,
    /// steering rate and yaw terms of the last tracked state.
    fn current_state(&self, ego: &EgoState) -> State {
        let mut s = self.state.unwrap_or([0.0; 11]);
        s[idx::X] = ego.pose.x;
        s[idx::Y] = ego.pose.y;
        s[idx::HEADING] = ego.pose.heading;
        s[idx::VX] = ego.speed;
        s[idx::VY] = 0.0;
        s[idx::AX] = ego.acceleration;
        s[idx::AY] = 0.0;
        s
    }

    /// The centerline along the rule layer's lane path from 10 m behind to 150 m ahead of the rear axle, shifted
    /// by the remaining lateral offset of a lane change under way.
    fn centerline(&self, map: &SimMap, v: f64) -> Vec<[f64; 3]> {
        let (path, s, _) = self.rule.path();
        let ahead = remaining(map, path, s).min(CENTERLINE_AHEAD);
        let lc = self.rule.lane_change();
        let v_ref = v.max(2.5);
        let lat = |ds: f64| match lc {
            Some((lat0, elapsed, duration)) => lat0 * (1.0 - smoothstep((elapsed + ds / v_ref) / duration)),
            None => 0.0,
        };
        let mut points: Vec<Point2> = Vec::new();
        let mut ds = -CENTERLINE_BEHIND;
        while ds <= ahead + 1e-9 {
            let p = path_pose(map, path, s + ds, lat(ds)).position();
            if points.last().is_none_or(|q| q.distance(p) > 0.05) {
                points.push(p);
            }
            ds += CENTERLINE_STEP;
        }
        let points = simplify_polyline(&points, SIMPLIFY_TOLERANCE);
        let n = points.len();
        (0..n)
            .map(|i| {
                let (a, b) = if i + 1 < n { (points[i], points[i + 1]) } else { (points[i - 1], points[i]) };
                [points[i].x, points[i].y, (b - a).angle()]
            })
            .collect()
    }

    /// The speed limit PDM-Closed's policies take fractions of: the rule layer's desired speed, lowered so
    /// that the ego reaches each curve ahead (within 80 m) at its speed with [`CURVE_DECEL`].
    fn speed_limit(&self, map: &SimMap, d: &Decision) -> f64 {
        let (path, s, _) = self.rule.path();
        let mut limit = d.v0;
        let mut off = map.p(path[0]).length - (s + PACIFICA.front_length);
        for id in path.iter().skip(1) {
            if off > 80.0 {
                break;
            }
            let p = map.p(*id);
            let vt = p.v_max.min(15.0) * self.rule.speed_factor();
            limit = limit.min((vt * vt + 2.0 * CURVE_DECEL * off.max(0.0)).sqrt());
            off += p.length;
        }
        limit.max(0.5)
    }

    fn input(&mut self, view: &WorldView<'_>, d: &Decision, state: &State) -> PdmClosedInput {
        let map = view.map;
        let pose = view.ego.pose;
        let center = PACIFICA.footprint(pose).center.position();
        let (path, _, _) = self.rule.path();
        let mut route_lanes: BTreeSet<MapId> = view.route.iter().flat_map(|b| interior(&map.map, *b)).collect();
        route_lanes.extend(path.iter().copied());
        let mut red: Vec<MapId> = d.red_ahead.clone();
        red.extend(d.stop_connector);
        red.sort_unstable();
        red.dedup();
        PdmClosedInput {
            t0_us: (view.t * 1e6).round() as i64,
            ego: *state,
            map: self.drivable.get_or_insert_with(|| DrivableCache::new(&map.map)).near(center),
            route_lane_ids: route_lanes.iter().map(|id| id.to_string()).collect(),
            centerline: self.centerline(map, view.ego.speed),
            speed_limit_mps: Some(self.speed_limit(map, d)),
            objects: view
                .bodies
                .iter()
                .filter(|b| b.center.distance(center) <= MAP_RADIUS)
                .map(tracked)
                .chain(self.stop_box(map, d))
                .collect(),
            red_lane_connectors: red.iter().map(|id| id.to_string()).collect(),
        }
    }

    /// A crosswalk stop inside a connector (no connector to turn red) as a virtual barrier across the lane, its
    /// near face [`STOP_BOX_AHEAD`] beyond the stop point, so that PDM-Closed's IDM (which keeps a metre to its
    /// leader) comes to rest at about the stop point.
    fn stop_box(&self, map: &SimMap, d: &Decision) -> Option<TrackedObject> {
        let stop = d.stop.filter(|_| crosswalk_stop(d))?;
        let (path, s, _) = self.rule.path();
        let depth = 0.5;
        let at = path_pose(map, path, s + PACIFICA.front_length + stop.max(0.0) + STOP_BOX_AHEAD + depth / 2.0, 0.0);
        Some(TrackedObject {
            token: "stop-box".to_string(),
            kind: drivestack_pdm::cache::AgentType::Barrier,
            x: at.x,
            y: at.y,
            heading: at.heading,
            length: depth,
            width: 3.0,
            vx: 0.0,
            vy: 0.0,
        })
    }

    /// Runs PDM-Closed; false when it cannot plan.
    fn replan(&mut self, view: &WorldView<'_>, d: &Decision, state: &State) -> bool {
        let input = self.input(view, d, state);
        match plan(&input, &self.config) {
            Ok(out) => {
                self.stats.plans += 1;
                self.plan = out.simulated.into_iter().nth(out.best).unwrap_or_default();
                self.taken = 0;
                self.planned_for = (d.stop_connector, d.red_ahead.clone(), crosswalk_stop(d));
                self.planned_lane_change = self.rule.lane_change().is_some();
                self.plan.len() >= 2
            }
            Err(_) => {
                self.plan.clear();
                false
            }
        }
    }
}

/// Whether the decision stops the ego before a crosswalk along a connector, not at a connector's entry.
fn crosswalk_stop(d: &Decision) -> bool {
    d.stop.is_some() && d.stop_connector.is_none()
}

/// A body as PDM-Closed's tracked object (box centre, global velocity; static objects have none).
fn tracked(b: &Body) -> TrackedObject {
    let kind = agent_type(b.kind);
    let v = if kind.is_agent() { b.velocity } else { Point2::default() };
    TrackedObject {
        token: b.id.to_string(),
        kind,
        x: b.center.x,
        y: b.center.y,
        heading: b.heading,
        length: b.length,
        width: b.width,
        vx: v.x,
        vy: v.y,
    }
}

impl EgoDriver for PdmClosedExpert {
    fn step(&mut self, view: &WorldView<'_>, dt: f64) -> EgoState {
        if self.rule.initialized() {
            self.rule.sync(view, dt);
        } else {
            self.rule.start(view);
        }
        let Some(d) = self.rule.decide(view) else {
            return EgoState { pose: view.ego.pose, speed: 0.0, acceleration: 0.0 };
        };
        let state = self.current_state(&view.ego);
        let stale = self.plan.len() < self.taken + 2
            || self.taken >= self.replan_every
            || self.planned_for.0 != d.stop_connector
            || self.planned_for.1 != d.red_ahead
            || self.planned_for.2 != crosswalk_stop(&d)
            || self.planned_lane_change != self.rule.lane_change().is_some();
        if stale && !self.replan(view, &d, &state) {
            self.stats.fallback_steps += 1;
            self.state = None;
            return self.rule.integrate(view, dt, &d);
        }
        self.stats.planned_steps += 1;
        let mut next = self.plan[self.taken + 1];
        self.taken += 1;

        // Guard: the front bumper stays before the stop point and GUARD_GAP short of the nearest body ahead.
        let v = view.ego.speed;
        let from = view.ego.pose;
        let step = Point2::new(next[idx::X] - from.x, next[idx::Y] - from.y);
        let forward = step.dot(from.direction());
        let limit =
            [d.hit.map(|h| h.gap - GUARD_GAP), d.stop].into_iter().flatten().fold(f64::INFINITY, f64::min).max(0.0);
        let mut speed = next[idx::VX].max(0.0);
        // Cap: when the rule layer's IDM (towards its stop point or the nearest body in its corridor, which is
        // wider than PDM-Closed's) brakes harder than the plan, the ego brakes as the rule-based expert would:
        // jerk-limited while comfortable, up to MAX_DECEL in an emergency.
        let a_plan = (speed - v) / dt;
        let a_idm = self.rule.idm_accel(&d);
        let a_rule = if a_idm < -COMFORT_DECEL {
            a_idm.max(-MAX_DECEL)
        } else {
            a_idm.max(view.ego.acceleration.min(0.0) - 5.0 * dt)
        };
        if a_rule < 0.0 && a_rule < a_plan - 0.3 && forward > 0.0 {
            let v_target = (v + a_rule * dt).max(0.0);
            let ds = if v + a_rule * dt >= 0.0 { (v + v_target) / 2.0 * dt } else { v * v / (2.0 * -a_rule) };
            if ds < forward {
                let f = ds / forward;
                next[idx::X] = from.x + step.x * f;
                next[idx::Y] = from.y + step.y * f;
                next[idx::HEADING] =
                    normalize_angle(from.heading + normalize_angle(next[idx::HEADING] - from.heading) * f);
            }
            speed = v_target.min(speed);
            self.stats.capped_steps += 1;
            self.plan.clear();
        }
        let step = Point2::new(next[idx::X] - from.x, next[idx::Y] - from.y);
        let forward = step.dot(from.direction());
        if forward < 0.0 {
            // Never backwards (the bicycle model moves with the old speed, so from a standstill the first step
            // does not move at all but gains speed: that speed is kept).
            next[idx::X] = from.x;
            next[idx::Y] = from.y;
            next[idx::HEADING] = from.heading;
        } else if forward > limit {
            // Never past the stop point or into the body ahead.
            let f = limit / forward;
            next[idx::X] = from.x + step.x * f;
            next[idx::Y] = from.y + step.y * f;
            next[idx::HEADING] = normalize_angle(from.heading + normalize_angle(next[idx::HEADING] - from.heading) * f);
            speed = speed.min(limit / dt);
            self.stats.guarded_steps += 1;
            // Replan from the state the guard left.
            self.plan.clear();
        }
        let acceleration = (speed - v) / dt;
        next[idx::VX] = speed;
        next[idx::AX] = acceleration;
        self.state = Some(next);
        EgoState { pose: Pose2::new(next[idx::X], next[idx::Y], next[idx::HEADING]), speed, acceleration }
    }
}
