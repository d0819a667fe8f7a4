//! The ego: the [`EgoDriver`] trait the world drives through, what the driver sees ([`WorldView`]), and the
//! first expert, [`RuleBasedExpert`]: IDM along its route, stops for red and for yellow when it can stop
//! comfortably, yields at intersections and to pedestrians, and changes lanes when its route asks for it.
//!
//! The world only ever calls the trait, so another expert (the scorer's PDM-Closed) can take the wheel without
//! touching the world.

use crate::motion::{
    lane_change_gap, nearest_in_corridor, smoothstep, smoothstep_rate, time_to_cover, Body, Corridor, Hit, Idm, EGO_ID,
};
use crate::simmap::{path_pose, project, SimMap};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::map::TurnType;
use drivestack_scene::{LightState, MapId, Pose2, PACIFICA};
use std::collections::BTreeMap;

/// The ego's kinematic state (rear axle, global frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoState {
    pub pose: Pose2,
    /// Speed along the heading, m/s (never negative).
    pub speed: f64,
    /// Longitudinal acceleration, m/s².
    pub acceleration: f64,
}

/// What the ego's driver sees at one 10 Hz step.
pub struct WorldView<'a> {
    /// Seconds since the start of the simulation.
    pub t: f64,
    pub map: &'a SimMap,
    pub ego: EgoState,
    /// Every other body of the world (vehicles, cyclists, pedestrians, static objects).
    pub bodies: &'a [Body],
    /// The ego's route from its current block on: roadblock and roadblock-connector ids.
    pub route: &'a [MapId],
    /// Lane connectors that other vehicles hold (are in, or have been granted to enter).
    pub claimed: &'a BTreeMap<MapId, Vec<u32>>,
}

impl WorldView<'_> {
    /// Whether another vehicle holds a connector that conflicts with `connector` ([`SimMap::ego_conflicts`])
    /// and has not yet left the part of it that comes near `connector`: a vehicle whose rear is past that
    /// zone (it is leaving the intersection, or ahead of the ego in the lane both merge into) no longer stands
    /// in the ego's way, and PDM-Closed (the scorer's progress reference) would not wait for it either.
    pub fn conflict_claimed(&self, connector: MapId) -> bool {
        self.map.ego_conflicts(connector).any(|c| {
            let Some(holders) = self.claimed.get(&c).filter(|v| !v.is_empty()) else { return false };
            let other = self.map.p(c);
            let zone_end = self.map.conflict_zone_end(connector, c);
            holders.iter().any(|id| {
                let Some(b) = self.bodies.iter().find(|b| b.id == *id) else { return true };
                let rear = project(other, b.center).station - b.length / 2.0;
                rear <= zone_end + CONFLICT_CLEAR
            })
        })
    }
}

/// Margin (m) past the conflict zone that a holder's rear must have reached before the ego ignores it.
const CONFLICT_CLEAR: f64 = 1.0;

/// A driver of the ego. Called once per simulation step; returns the ego's state `dt` seconds later.
pub trait EgoDriver: Send {
    fn step(&mut self, view: &WorldView<'_>, dt: f64) -> EgoState;
}

#[derive(Debug, Clone, Copy)]
struct LaneChange {
    lat0: f64,
    elapsed: f64,
    duration: f64,
}

/// The first rule-based expert (see the module docs). Partial by design: it has no look-ahead planning beyond
/// IDM and rules; PDM-Closed replaces it.
pub struct RuleBasedExpert {
    idm: Idm,
    /// Pieces it drives along; the rear axle is at station `s` of `path[0]`, `lat` to the left.
    path: Vec<MapId>,
    s: f64,
    lat: f64,
    lc: Option<LaneChange>,
    v: f64,
    a: f64,
    /// A connector taken off the route when a lane change for the route could not be made.
    forced: Option<MapId>,
    /// Fraction of the speed limit it drives at.
    speed_factor: f64,
    initialized: bool,
}

/// Normal deceleration limit (m/s²); harder braking only in emergencies.
pub(crate) const COMFORT_DECEL: f64 = 3.0;
pub(crate) const MAX_DECEL: f64 = 8.0;
const MAX_ACCEL: f64 = 2.0;
/// The ego's front bumper stops this far before a stop point.
pub(crate) const STOP_MARGIN: f64 = 1.0;
/// Where IDM brings the front bumper to rest before a stop point (the hard guard still never passes it).
const STOP_REST: f64 = 1.0;

impl RuleBasedExpert {
    /// `speed_factor` (clamped to [0.8, 1]) scales the speed limit it drives at.
    pub fn new(speed_factor: f64) -> Self {
        Self {
            idm: Idm { a_max: 1.6, b: 2.0, headway: 1.4, s0: 2.5 },
            path: Vec::new(),
            s: 0.0,
            lat: 0.0,
            lc: None,
            v: 0.0,
            a: 0.0,
            forced: None,
            speed_factor: speed_factor.clamp(0.8, 1.0),
            initialized: false,
        }
    }

    fn init(&mut self, view: &WorldView<'_>) {
        self.v = view.ego.speed;
        let p = view.ego.pose.position();
        let lanes: Vec<MapId> = view
            .route
            .first()
            .and_then(|rb| view.map.map.roadblock(*rb))
            .map(|rb| rb.lane_ids.clone())
            .unwrap_or_default();
        let mut best: Option<(f64, MapId, f64, f64)> = None;
        for id in lanes {
            let q = project(view.map.p(id), p);
            if best.is_none_or(|b| q.lateral.abs() < b.0) {
                best = Some((q.lateral.abs(), id, q.station, q.lateral));
            }
        }
        if let Some((_, id, s, lat)) = best {
            self.path = vec![id];
            self.s = s;
            self.lat = lat;
        }
        self.initialized = true;
    }

    /// Rebuilds the path ahead of the current piece from the route; returns the lane of the current roadblock
    /// the route needs, when it is not the current one.
    fn plan(&mut self, view: &WorldView<'_>) -> Option<MapId> {
        let map = view.map;
        let &cur = self.path.first()?;
        let mut path = vec![cur];
        let mut need = None;
        let mut ahead = map.p(cur).length - self.s;
        let mut ri = view.route.iter().position(|b| *b == map.p(cur).block);
        let mut id = cur;
        while ahead < 200.0 {
            let piece = map.p(id);
            let next = if piece.is_connector {
                piece.next.first().copied()
            } else if let Some(f) = self.forced.filter(|f| map.p(*f).prev.contains(&id)) {
                Some(f)
            } else if let Some(r) = ri {
                let Some(&rbc) = view.route.get(r + 1) else { break };
                let Some(conn) = map.map.roadblock_connector(rbc) else { break };
                let own = conn.lane_connector_ids.iter().copied().find(|c| map.p(*c).prev.contains(&id));
                match own {
                    Some(c) => Some(c),
                    None => {
                        if id == cur {
                            need = needed_lane(view.map, id, &conn.lane_connector_ids);
                        }
                        break;
                    }
                }
            } else {
                // Off the route: keep to the lane graph, straight where possible.
                piece
                    .next
                    .iter()
                    .copied()
                    .find(|c| map.p(*c).turn == Some(TurnType::Straight))
                    .or_else(|| piece.next.first().copied())
            };
            let Some(n) = next else { break };
            path.push(n);
            ahead += map.p(n).length;
            ri = ri.and_then(|r| {
                let b = map.p(n).block;
                if view.route.get(r + 1) == Some(&b) {
                    Some(r + 1)
                } else if view.route.get(r) == Some(&b) {
                    Some(r)
                } else {
                    None
                }
            });
            id = n;
        }
        self.path = path;
        need
    }
}

/// Half width of the band around a connector's baseline in which a pedestrian on its crosswalk is in the ego's
/// path: a lane's half width plus a margin for the ego's swept corners.
const CROSSING_BAND: f64 = 1.75 + 1.25;
/// A crosswalk that begins more than this far along a connector (m) is waited for at the crosswalk, not at the
/// connector's entry: the far-side crosswalk of a turn, after the intersection.
const FAR_CROSSWALK: f64 = 4.0;
/// Where the ego waits before a crosswalk along a connector: the front this far before its edge (m).
pub(crate) const CROSSWALK_MARGIN: f64 = 1.5;
/// Seconds ahead for which a walker's position (at its current velocity) counts as about to enter that band.
const CROSSING_LOOKAHEAD_S: f64 = 2.5;

/// The station on connector `c` where the first crosswalk with a pedestrian in the ego's path over it begins
/// (None: no such walker). A walker is in the path when it is within [`CROSSING_BAND`] of the connector's
/// baseline where it crosses, now or at its current velocity within [`CROSSING_LOOKAHEAD_S`]. Walkers
/// elsewhere on the crosswalk (the far lanes) do not stop the ego; a walker who later steps into its corridor
/// still does, through the corridor check. Crosswalks that begin before station `from` (where the ego's front
/// is) are not looked at.
fn walkers_on_crosswalks(view: &WorldView<'_>, c: MapId, from: f64) -> Option<f64> {
    let piece = view.map.p(c);
    piece
        .crosswalks
        .iter()
        .filter(|(_, s_in, _)| *s_in >= from)
        .filter(|(k, s_in, s_out)| {
            let poly = &view.map.crosswalks[*k].polygon;
            let in_band = |p: drivestack_scene::Point2| {
                let q = project(piece, p);
                q.station > s_in - 1.0 && q.station < s_out + 1.0 && q.lateral.abs() < CROSSING_BAND
            };
            view.bodies.iter().filter(|b| b.pedestrian && !b.sidewalk).any(|b| {
                let on = poly.contains(b.center);
                let soon = b.center + b.velocity * CROSSING_LOOKAHEAD_S;
                (on && in_band(b.center))
                    || ((on || poly.contains(soon))
                        && (1..=5).any(|i| in_band(b.center + b.velocity * (0.5 * i as f64))))
            })
        })
        .map(|(_, s_in, _)| *s_in)
        .min_by(f64::total_cmp)
}

/// Acceleration the ego's left-turn gap check assumes from its current speed (m/s²): PDM-Closed's IDM starts
/// at about 1.4 m/s² from a stop.
const LEFT_TURN_ACCEL: f64 = 1.5;
/// Seconds between the ego's rear leaving a crossing's conflict zone and an oncoming vehicle reaching it.
const LEFT_TURN_MARGIN_S: f64 = 0.5;

/// Whether the ego, about to turn left across connector `c` (its front `d` before the entry, at speed `v`),
/// must wait for oncoming traffic: the gap acceptance of a driver turning left. For each connector `x` that
/// crosses `c` going straight or right, the ego needs the time to bring its rear past the conflict zone with
/// `x` (from its speed at [`LEFT_TURN_ACCEL`], at most the connector's speed) plus [`LEFT_TURN_MARGIN_S`]; a
/// vehicle on a lane into `x` that reaches the start of that zone sooner blocks the turn, and so does a vehicle
/// moving on `x` that has not yet left the zone. Permissive lefts yield, as the rule of the road says. (Before,
/// the ego waited for the time to clear the whole connector from a crawl, about 8 s, against every oncoming lane
/// and counted the straight connector beside it as oncoming; the scorer's progress reference, PDM-Closed, waits
/// for none.)
fn oncoming_blocks_left(view: &WorldView<'_>, c: MapId, d: f64, v: f64, speed_factor: f64) -> bool {
    let map = view.map;
    let piece = map.p(c);
    let crossing = crossing_movements(map, c);
    if crossing.is_empty() {
        return false;
    }
    let v_cap = (piece.v_max.min(15.0) * speed_factor).max(1.0);
    let clear_s = |x: MapId| {
        let dist = (d + map.conflict_zone_end(x, c)).max(0.0) + PACIFICA.length();
        time_to_cover(dist, v, LEFT_TURN_ACCEL, v_cap) + LEFT_TURN_MARGIN_S
    };
    view.bodies.iter().any(|b| {
        let Some(lane) = b.lane else { return false };
        let bp = map.p(lane);
        let vb = b.velocity.norm();
        if bp.is_connector {
            if !crossing.contains(&lane) || vb <= 0.3 {
                return false;
            }
            let q = project(bp, b.center);
            return q.station - b.length / 2.0 <= map.conflict_zone_end(c, lane) + CONFLICT_CLEAR;
        }
        let to_entry = bp.length - project(bp, b.center).station - b.length / 2.0;
        if to_entry <= -0.5 || vb <= 1.0 {
            return false;
        }
        bp.next.iter().filter(|x| crossing.contains(x)).any(|&x| {
            map.light(x, view.t) != Some(LightState::Red)
                && (to_entry + map.conflict_zone_start(c, x)) / vb < clear_s(x)
        })
    })
}

/// The oncoming movements a left connector `c` crosses: its straight and right conflicts, less the connectors
/// leaving the roadblock the ego turns from (they carry traffic beside or behind the ego). Empty for a
/// connector that is not a left turn.
fn crossing_movements(map: &SimMap, c: MapId) -> Vec<MapId> {
    if map.p(c).turn != Some(TurnType::Left) {
        return Vec::new();
    }
    let approach = |x: MapId| map.p(x).prev.first().map(|l| map.p(*l).block);
    let own = approach(c);
    map.ego_conflicts(c)
        .filter(|x| matches!(map.p(*x).turn, Some(TurnType::Straight) | Some(TurnType::Right)))
        .filter(|x| own.is_none() || approach(*x) != own)
        .collect()
}

/// Seconds of signal time that must remain before red for the ego to pull into a permissive left and wait
/// there: a wait inside the connector when its light turns red would break traffic-light compliance.
const LEFT_PULL_IN_MIN_S: f64 = 10.0;
/// Where the ego's front waits inside a permissive left: this far before it comes within
/// [`FOOTPRINT_CLEARANCE`](crate::simmap::FOOTPRINT_CLEARANCE) of an oncoming movement (m).
const LEFT_WAIT_MARGIN: f64 = 1.0;

/// Where the ego's front waits for a gap in oncoming traffic when it pulls forward into left connector `c`,
/// as drivers turning left do (see [`left_wait_station`]): None when the ego waits at the entry instead, as it
/// does when the light turns red within [`LEFT_PULL_IN_MIN_S`]. While the ego has green its near crosswalk,
/// which crosses its own approach, has no walk signal, so its rear may stand on it.
fn left_wait_point(view: &WorldView<'_>, c: MapId) -> Option<f64> {
    let w = left_wait_station(view, c)?;
    (view.map.time_to_red(c, view.t, LEFT_PULL_IN_MIN_S) >= LEFT_PULL_IN_MIN_S).then_some(w)
}

/// The station on left connector `c` where the ego's front waits for oncoming traffic: where `c` first comes
/// within [`FOOTPRINT_CLEARANCE`](crate::simmap::FOOTPRINT_CLEARANCE) of an oncoming movement that may move now (its light not red: the cross
/// street's movements wait while the ego has green), less [`LEFT_WAIT_MARGIN`]. None: no such movement, or a
/// wait point within 2 m of the entry.
fn left_wait_station(view: &WorldView<'_>, c: MapId) -> Option<f64> {
    let map = view.map;
    let first = crossing_movements(map, c)
        .into_iter()
        .filter(|x| map.light(*x, view.t) != Some(LightState::Red))
        .filter_map(|x| map.clearance_start(x, c))
        .min_by(f64::total_cmp)?;
    let w = first - LEFT_WAIT_MARGIN;
    (w >= 2.0).then_some(w)
}

/// The lane of `lane`'s roadblock, nearest to it, that one of `connectors` leaves from.
fn needed_lane(map: &SimMap, lane: MapId, connectors: &[MapId]) -> Option<MapId> {
    let l = map.map.lane(lane)?;
    let rb = map.map.roadblock(l.roadblock_id)?;
    rb.lane_ids
        .iter()
        .filter(|id| connectors.iter().any(|c| map.p(*c).prev.contains(id)))
        .filter_map(|id| map.map.lane(*id))
        .min_by_key(|o| (o.index as i64 - l.index as i64).abs())
        .map(|o| o.id)
}

/// What the rule-based layer decides at one step, before it moves: the nearest obstacle in its corridor, where
/// it must stop, and how fast it may drive. [`RuleBasedExpert`] drives by it with IDM; [`crate::PdmClosedExpert`]
/// turns the stop into a virtual red light for PDM-Closed and guards PDM-Closed's step with it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Decision {
    /// Nearest body in the corridor ahead.
    pub hit: Option<Hit>,
    /// Distance from the front bumper to the stop point: [`STOP_MARGIN`] before the entry of `stop_connector`,
    /// or [`CROSSWALK_MARGIN`] before a crosswalk further along a connector (then `stop_connector` is None).
    pub stop: Option<f64>,
    /// The first connector ahead when the ego must stop before its entry (red, a yellow it cannot clear, a
    /// conflicting connector held by another vehicle, oncoming traffic for a permissive left, or pedestrians on
    /// a crosswalk at its entry).
    pub stop_connector: Option<MapId>,
    /// Connectors of the path ahead (within 90 m of the front) whose light is red now.
    pub red_ahead: Vec<MapId>,
    /// Upper bound on the acceleration from the curves ahead (m/s², infinite when none).
    pub a_curve: f64,
    /// Desired speed on the current piece (m/s).
    pub v0: f64,
}

impl RuleBasedExpert {
    /// Whether the first step has been taken (the path is set up).
    pub(crate) fn initialized(&self) -> bool {
        self.initialized
    }

    /// The pieces ahead and the rear axle's station and lateral offset on the first one.
    pub(crate) fn path(&self) -> (&[MapId], f64, f64) {
        (&self.path, self.s, self.lat)
    }

    /// The lane change under way: (lateral offset at its start, seconds elapsed, duration).
    pub(crate) fn lane_change(&self) -> Option<(f64, f64, f64)> {
        self.lc.map(|l| (l.lat0, l.elapsed, l.duration))
    }

    /// The speed-limit fraction it drives at.
    pub(crate) fn speed_factor(&self) -> f64 {
        self.speed_factor
    }

    /// First step: the lane of the route's first block nearest to the ego.
    pub(crate) fn start(&mut self, view: &WorldView<'_>) {
        if !self.initialized {
            self.init(view);
        }
    }

    /// Follows an ego that another planner moved: re-projects the rear axle onto the path (dropping pieces it
    /// has left), takes over its speed and acceleration, and advances the lane change under way by `dt`.
    pub(crate) fn sync(&mut self, view: &WorldView<'_>, dt: f64) {
        let map = view.map;
        let p = view.ego.pose.position();
        self.v = view.ego.speed;
        self.a = view.ego.acceleration;
        for k in 0..self.path.len().min(4) {
            let q = project(map.p(self.path[k]), p);
            if q.station <= map.p(self.path[k]).length || k + 1 == self.path.len() {
                for done in self.path.drain(..k) {
                    if self.forced == Some(done) {
                        self.forced = None;
                    }
                }
                self.s = q.station;
                self.lat = q.lateral;
                break;
            }
        }
        if let Some(lc) = &mut self.lc {
            lc.elapsed += dt;
            if lc.elapsed >= lc.duration {
                self.lc = None;
            }
        }
    }

    /// Re-plans the path, starts lane changes (or leaves the route when one cannot be made in time) and finds
    /// the obstacle, stop and curve limits ahead. `None` when it has no path.
    pub(crate) fn decide(&mut self, view: &WorldView<'_>) -> Option<Decision> {
        if self.path.is_empty() {
            return None;
        }
        let map = view.map;
        let v = self.v;
        let origin = view.ego.pose.position();
        let need = self.plan(view);

        // Lane change towards the lane the route needs.
        let cur = self.path[0];
        let cur_piece = map.p(cur);
        let to_end = cur_piece.length - (self.s + PACIFICA.front_length);
        if let (Some(target), None) = (need, self.lc) {
            let (ci, ti) = (map.map.lane(cur).map(|l| l.index), map.map.lane(target).map(|l| l.index));
            let neighbor = match (ci, ti) {
                (Some(c), Some(t)) if t < c => cur_piece.left,
                (Some(c), Some(t)) if t > c => cur_piece.right,
                _ => None,
            };
            let mut changed = false;
            if let Some(n) = neighbor {
                if v > 2.5 && to_end > v * 3.0 + 8.0 && self.lat.abs() < 0.3 {
                    let np = map.p(n);
                    let q = project(np, origin);
                    let center = q.station + PACIFICA.rear_axle_to_center();
                    if lane_change_gap(map, n, center, PACIFICA.length(), v, EGO_ID, origin, view.bodies).is_some() {
                        self.path = vec![n];
                        self.s = q.station;
                        self.lat = q.lateral;
                        self.lc = Some(LaneChange {
                            lat0: q.lateral,
                            elapsed: 0.0,
                            duration: (to_end / v.max(1.0) - 1.0).clamp(3.0, 4.5),
                        });
                        changed = true;
                        self.plan(view);
                    }
                }
            }
            if !changed && to_end < (v * 3.0).max(20.0) && self.forced.is_none() {
                // The lane change did not happen in time: leave the route from this lane (the world reroutes).
                let p = map.p(cur);
                self.forced = p
                    .next
                    .iter()
                    .copied()
                    .find(|c| map.p(*c).turn == Some(TurnType::Straight))
                    .or_else(|| p.next.first().copied());
                self.plan(view);
            }
        }
        if self.forced.is_some_and(|f| !self.path.contains(&f))
            && self.path.first().is_some_and(|p| !map.p(*p).is_connector)
        {
            let f = self.forced.expect("checked");
            if !map.p(f).prev.contains(&self.path[0]) {
                self.forced = None;
            }
        }

        // Longitudinal control.
        let cur_piece = map.p(self.path[0]);
        let v0 = cur_piece.v_max.min(15.0) * self.speed_factor;
        let front = self.s + PACIFICA.front_length;
        let rear = self.s - PACIFICA.rear_length;
        // The rear axle follows the baseline; on a curve the front corners leave it on the outside by about
        // front_length²/(2R) (`reach`).
        let hw = PACIFICA.width / 2.0 + 0.45;
        let corridor = Corridor {
            front,
            rear,
            lookahead: (v * 4.0 + 25.0).clamp(30.0, 80.0),
            lat_lo: self.lat.min(0.0) - hw,
            lat_hi: self.lat.max(0.0) + hw,
            reach: PACIFICA.front_length,
        };
        let mut hit = nearest_in_corridor(map, &self.path, &corridor, EGO_ID, view.bodies.iter(), origin);
        if let Some(h) = hit {
            if self.try_pass(view, h) {
                self.plan(view);
                let corridor = Corridor { lat_lo: self.lat.min(0.0) - hw, lat_hi: self.lat.max(0.0) + hw, ..corridor };
                hit = nearest_in_corridor(map, &self.path, &corridor, EGO_ID, view.bodies.iter(), origin);
            }
        }
        // A lane change to pass moves the ego onto another piece: its front's station there.
        let front = self.s + PACIFICA.front_length;
        // Stops: the first connector ahead whose entry the front has not crossed, or a crosswalk with walkers
        // in the ego's path further along it (or along the connector the ego is in): the ego waits just before
        // that crosswalk, as PDM-Closed (the scorer's progress reference) would, not at the connector's entry.
        let mut stop: Option<f64> = None;
        let mut stop_connector: Option<MapId> = None;
        let mut offset = 0.0;
        for (k, id) in self.path.iter().enumerate() {
            let p = map.p(*id);
            let d = offset - front;
            if d > 90.0 {
                break;
            }
            if p.is_connector && (k == 0 || d <= -0.05) {
                // Inside this connector: only the crosswalks the front has not reached can stop the ego here (a
                // stop point the front has just passed is negative: the ego holds where it is).
                let mut inner = walkers_on_crosswalks(view, *id, -d - 0.05).map(|s_in| d + s_in - CROSSWALK_MARGIN);
                // In a permissive left (pulled in to wait, or entered on a gap that has closed): the front holds
                // before the oncoming conflict zone while oncoming traffic blocks and it can still stop there.
                if let Some(w) = left_wait_station(view, *id).map(|w| d + w) {
                    if w > -0.05
                        && (v < 0.5 || w >= v * v / (2.0 * COMFORT_DECEL))
                        && oncoming_blocks_left(view, *id, d, v, self.speed_factor)
                    {
                        inner = Some(inner.map_or(w.max(0.0), |s| s.min(w.max(0.0))));
                    }
                }
                if let Some(s) = inner {
                    stop = Some(s);
                    break;
                }
            } else if k > 0 && p.is_connector {
                let signal_or_claim = match map.light(*id, view.t) {
                    Some(LightState::Red) => true,
                    Some(LightState::Yellow) => {
                        let comfortable = d >= v * v / (2.0 * 3.5);
                        let ttr = map.time_to_red(*id, view.t, 10.0);
                        comfortable || v < 0.5 || d / v > ttr - 0.5
                    }
                    _ => false,
                } || view.conflict_claimed(*id);
                let can_stop = |to: f64| to >= v * v / (2.0 * COMFORT_DECEL);
                let blocked = !signal_or_claim && oncoming_blocks_left(view, *id, d, v, self.speed_factor);
                // Oncoming traffic blocks a permissive left: pull forward to the wait point when allowed.
                let wait =
                    blocked.then(|| left_wait_point(view, *id)).flatten().map(|w| d + w).filter(|w| can_stop(*w));
                let must_stop = signal_or_claim || (blocked && wait.is_none() && can_stop(d - STOP_MARGIN));
                if must_stop {
                    stop = Some(d - STOP_MARGIN);
                    stop_connector = Some(*id);
                } else {
                    match walkers_on_crosswalks(view, *id, 0.0) {
                        Some(s_in) if s_in <= FAR_CROSSWALK => {
                            stop = Some(d - STOP_MARGIN);
                            stop_connector = Some(*id);
                        }
                        walk => {
                            stop = [walk.map(|s_in| d + s_in - CROSSWALK_MARGIN), wait]
                                .into_iter()
                                .flatten()
                                .min_by(f64::total_cmp);
                        }
                    }
                }
                break;
            }
            offset += p.length;
        }
        // Slow down for curves ahead.
        let mut a_curve = f64::INFINITY;
        let mut off = map.p(self.path[0]).length - front;
        for id in self.path.iter().skip(1) {
            let p = map.p(*id);
            if off > 80.0 {
                break;
            }
            let vt = p.v_max.min(15.0) * self.speed_factor;
            if vt < v {
                a_curve = a_curve.min((vt * vt - v * v) / (2.0 * off.max(1.0)));
            }
            off += p.length;
        }
        let mut red_ahead = Vec::new();
        let mut offset = 0.0;
        for (k, id) in self.path.iter().enumerate() {
            let p = map.p(*id);
            let d = offset - front;
            if d > 90.0 {
                break;
            }
            if k > 0 && p.is_connector && d > -0.05 && map.light(*id, view.t) == Some(LightState::Red) {
                red_ahead.push(*id);
            }
            offset += p.length;
        }
        Some(Decision { hit, stop, stop_connector, red_ahead, a_curve, v0 })
    }

    /// Starts a lane change into a next lane to pass what blocks the ego's lane ahead: a standing object
    /// (double-parked car, barrier) or a cyclist well below the ego's desired speed, not a queue at an
    /// intersection. Needs room on the current lane and a safe gap in the next one; true when it started.
    fn try_pass(&mut self, view: &WorldView<'_>, h: Hit) -> bool {
        if self.lc.is_some() || self.path.is_empty() {
            return false;
        }
        let map = view.map;
        let cur = map.p(self.path[0]);
        if cur.is_connector || self.lat.abs() > 0.3 {
            return false;
        }
        let Some(b) = view.bodies.iter().find(|b| b.id == h.id) else { return false };
        let v0 = cur.v_max.min(15.0) * self.speed_factor;
        let standing = b.lane.is_none() && !b.pedestrian && b.velocity.norm() < 0.3;
        let slow_cyclist = b.kind == drivestack_scene::AgentKind::Bicycle && h.speed < 0.6 * v0;
        let v = self.v;
        if !(standing || slow_cyclist) || h.gap > 50.0 || h.gap < if v < 2.5 { 6.0 } else { 3.0 } {
            return false;
        }
        // The obstacle must stand on this lane, with room after it before the lane ends.
        let q = project(cur, b.center);
        let to_end = cur.length - (self.s + PACIFICA.front_length);
        if q.station > cur.length - 8.0 || to_end < h.gap + 20.0 {
            return false;
        }
        let origin = view.ego.pose.position();
        for n in [cur.left, cur.right].into_iter().flatten() {
            let np = map.p(n);
            // The next lane itself must be free of the obstacle.
            let qb = project(np, b.center);
            let (sin, cos) = normalize_angle(b.heading - qb.heading).sin_cos();
            let half = (b.length / 2.0 * sin).abs() + (b.width / 2.0 * cos).abs();
            if qb.lateral.abs() - half < 1.75 - 0.2 {
                continue;
            }
            let qe = project(np, origin);
            let center = qe.station + PACIFICA.rear_axle_to_center();
            if lane_change_gap(map, n, center, PACIFICA.length(), v, EGO_ID, origin, view.bodies).is_none() {
                continue;
            }
            self.path = vec![n];
            self.s = qe.station;
            self.lat = qe.lateral;
            let duration = (h.gap / v.max(1.0) * 0.8).clamp(2.5, 4.0);
            self.lc = Some(LaneChange { lat0: qe.lateral, elapsed: 0.0, duration });
            return true;
        }
        false
    }

    /// The IDM acceleration under a [`Decision`] (before the comfort and jerk limits): the stop point or the
    /// obstacle ahead, whichever is nearer, as the leader; the curve bound below [`COMFORT_DECEL`] only.
    pub(crate) fn idm_accel(&self, d: &Decision) -> f64 {
        // A stop point is a leader whose jam distance ends STOP_REST before it, so that the ego comes to rest
        // about where PDM-Closed (the scorer's progress reference) does, not a jam distance further back.
        let stop_leader = |s: f64| ((s + self.idm.s0 - STOP_REST).max(0.0), 0.0);
        let leader = match (d.hit, d.stop) {
            (Some(h), Some(s)) if s < h.gap => Some(stop_leader(s)),
            (Some(h), _) => Some((h.gap, h.speed)),
            (None, Some(s)) => Some(stop_leader(s)),
            (None, None) => None,
        };
        self.idm.accel(self.v, d.v0, leader).min(d.a_curve.max(-COMFORT_DECEL))
    }

    /// Moves the ego one step by IDM under a [`Decision`]: the rule-based expert's own motion.
    pub(crate) fn integrate(&mut self, view: &WorldView<'_>, dt: f64, d: &Decision) -> EgoState {
        let map = view.map;
        let v = self.v;
        let (hit, stop) = (d.hit, d.stop);
        let a_idm = self.idm_accel(d);
        let mut a = if a_idm < -COMFORT_DECEL { a_idm.max(-MAX_DECEL) } else { a_idm.min(MAX_ACCEL) };
        if a > self.a {
            a = a.min(self.a + 4.0 * dt);
        } else if a_idm > -2.0 {
            a = a.max(self.a - 5.0 * dt);
        }
        let mut v_new = (v + a * dt).max(0.0);
        let mut ds = if v + a * dt >= 0.0 { (v + v_new) / 2.0 * dt } else { v * v / (2.0 * -a) };
        // Hard guard: never past a stop point or into the nearest obstacle.
        let limit = [hit.map(|h| h.gap - 0.5), stop].into_iter().flatten().fold(f64::INFINITY, f64::min);
        if ds > limit.max(0.0) {
            ds = limit.max(0.0);
            v_new = v_new.min(ds / dt);
        }
        let a_out = (v_new - v) / dt;
        self.v = v_new;
        self.a = a_out;
        self.s += ds;
        while self.path.len() > 1 && self.s > map.p(self.path[0]).length {
            self.s -= map.p(self.path[0]).length;
            let done = self.path.remove(0);
            if self.forced == Some(done) {
                self.forced = None;
            }
        }
        // Lateral motion (none while standing: a car does not move sideways).
        let moving = v_new > crate::motion::LATERAL_MIN_SPEED;
        let lat_rate;
        match &mut self.lc {
            Some(_) if !moving => lat_rate = 0.0,
            Some(lc) => {
                lc.elapsed += dt;
                let x = lc.elapsed / lc.duration;
                self.lat = lc.lat0 * (1.0 - smoothstep(x));
                lat_rate = -lc.lat0 * smoothstep_rate(x) / lc.duration;
                if x >= 1.0 {
                    self.lc = None;
                    self.lat = 0.0;
                }
            }
            None if !moving => lat_rate = 0.0,
            None => {
                let target = self.lat * (1.0 - (dt / 1.5).min(1.0));
                lat_rate = (target - self.lat) / dt;
                self.lat = target;
            }
        }
        let mut pose = path_pose(map, &self.path, self.s, self.lat);
        pose.heading = drivestack_scene::geom::normalize_angle(pose.heading + (lat_rate / v_new.max(2.0)).atan());
        EgoState { pose, speed: v_new, acceleration: a_out }
    }
}

impl EgoDriver for RuleBasedExpert {
    fn step(&mut self, view: &WorldView<'_>, dt: f64) -> EgoState {
        self.start(view);
        match self.decide(view) {
            Some(d) => self.integrate(view, dt, &d),
            None => EgoState { pose: view.ego.pose, speed: 0.0, acceleration: 0.0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::sim_map;
    use crate::roadnet::{generate_map, MapConfig};
    use drivestack_scene::{AgentKind, Point2};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn map(seed: u64) -> SimMap {
        let gm = generate_map(&MapConfig::default(), "m", &mut ChaCha8Rng::seed_from_u64(seed)).expect("map");
        sim_map(&gm)
    }

    fn walker(at: Point2) -> Body {
        Body {
            id: 9,
            kind: AgentKind::Pedestrian,
            center: at,
            heading: 0.0,
            length: 0.6,
            width: 0.6,
            velocity: Point2::default(),
            height: 1.7,
            pedestrian: true,
            sidewalk: false,
            lane: None,
        }
    }

    /// The world as the ego sees it at rest at time 0 among `bodies`, with `claimed` connectors.
    fn view_at_rest<'a>(map: &'a SimMap, bodies: &'a [Body], claimed: &'a BTreeMap<MapId, Vec<u32>>) -> WorldView<'a> {
        WorldView {
            t: 0.0,
            map,
            ego: EgoState { pose: Pose2::IDENTITY, speed: 0.0, acceleration: 0.0 },
            bodies,
            route: &[],
            claimed,
        }
    }

    /// A rule-based expert started from `view`, if its path begins on `lane`.
    fn started_on(view: &WorldView<'_>, lane: MapId) -> Option<RuleBasedExpert> {
        let mut ego = RuleBasedExpert::new(1.0);
        ego.start(view);
        (ego.path.first() == Some(&lane)).then_some(ego)
    }

    /// A rule-based expert with its rear axle at station `rear` of connector `c`, bound for lane `after`.
    fn inside_connector(c: MapId, after: MapId, rear: f64) -> RuleBasedExpert {
        let mut ego = RuleBasedExpert::new(1.0);
        ego.path = vec![c, after];
        ego.s = rear;
        ego.initialized = true;
        ego
    }

    fn cone(at: Point2) -> Body {
        Body { kind: AgentKind::TrafficCone, length: 0.4, width: 0.4, pedestrian: false, ..walker(at) }
    }

    /// A corridor widens for off-tracking on the curved piece only: an object just outside it beside the
    /// straight lane before a turn is not an obstacle (it was, and movers stopped behind shoulder objects for
    /// good), the same offset on the turn itself is.
    #[test]
    fn off_tracking_widens_the_corridor_on_the_curve_alone() {
        use crate::motion::{nearest_in_corridor, Corridor};
        use crate::simmap::piece_off_tracking;
        let map = map(3);
        let hw = PACIFICA.width / 2.0 + 0.45;
        let mut checked = 0;
        for c in map.pieces().iter().filter(|p| p.is_connector) {
            let (left, right) = piece_off_tracking(c, PACIFICA.front_length);
            let extra = left.max(right);
            let (Some(&lane), Some(&after)) = (c.prev.first(), c.next.first()) else { continue };
            let l = map.p(lane);
            if extra < 0.6 || l.length < 40.0 {
                continue;
            }
            let side = if left > 0.0 { 1.0 } else { -1.0 };
            let off = side * (hw + 0.2 + 0.2);
            let path = [lane, c.id, after];
            let corridor = Corridor {
                front: l.length - 30.0,
                rear: l.length - 35.0,
                lookahead: 30.0 + c.length,
                lat_lo: -hw,
                lat_hi: hw,
                reach: PACIFICA.front_length,
            };
            let beside = cone(path_pose(&map, &[lane], l.length - 15.0, off).position());
            assert_eq!(nearest_in_corridor(&map, &path, &corridor, 0, [beside].iter(), beside.center), None);
            let on_turn = cone(path_pose(&map, &[c.id], c.length / 2.0, off).position());
            let hit = nearest_in_corridor(&map, &path, &corridor, 0, [on_turn].iter(), on_turn.center);
            assert!(hit.is_some_and(|h| h.id == on_turn.id), "connector {}: extra {extra}", c.id);
            checked += 1;
        }
        assert!(checked > 0, "no tight turn on the map");
    }

    /// A sidewalk walker counts where it is; a walker who may step onto the road also where it will be in 2 s.
    #[test]
    fn sidewalk_walkers_are_not_extrapolated_onto_the_road() {
        use crate::motion::{nearest_in_corridor, Corridor};
        let map = map(3);
        let l = map.pieces().iter().find(|p| !p.is_connector && p.length > 60.0).expect("a long lane");
        let hw = PACIFICA.width / 2.0 + 0.45;
        let corridor = Corridor { front: 10.0, rear: 5.0, lookahead: 40.0, lat_lo: -hw, lat_hi: hw, reach: 3.9 };
        let pose = path_pose(&map, &[l.id], 30.0, -(hw + 2.0));
        // Walking towards the lane's baseline at 1.5 m/s: in 2 s it is inside the corridor.
        let toward = pose.direction().perp() * 1.5;
        let crosser = Body { velocity: toward, heading: toward.angle(), ..walker(pose.position()) };
        let hit = nearest_in_corridor(&map, &[l.id], &corridor, 0, [crosser].iter(), crosser.center);
        assert!(hit.is_some(), "a walker heading onto the road is an obstacle");
        let on_sidewalk = Body { sidewalk: true, ..crosser };
        assert_eq!(nearest_in_corridor(&map, &[l.id], &corridor, 0, [on_sidewalk].iter(), crosser.center), None);
    }

    /// Walkers wait for a crossing on the sidewalk, off the curb: every walking path ends more than 1.25 m beyond
    /// the lane edge of every lane and connector. (A curb-to-curb path ends 0.73 m beyond it on these maps, 2.48 m
    /// from the nearest baseline; the setback along the path takes the nearest end to 3.35 m.)
    #[test]
    fn crossing_walkers_wait_off_the_curb() {
        let map = map(3);
        assert!(!map.crosswalks.is_empty());
        for cw in &map.crosswalks {
            let pts = cw.path.points();
            for end in [pts[0], pts[pts.len() - 1]] {
                assert!(!map.map.is_drivable(end), "crosswalk {}: path end {end:?} on the road", cw.id);
                let nearest = map
                    .pieces()
                    .iter()
                    .map(|p| p.baseline.project(end).point.distance(end))
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest > 1.75 + 1.25, "crosswalk {}: path end {nearest:.2} m from a baseline", cw.id);
            }
        }
    }

    /// The ego waits for a walker on the far-side crosswalk of a turn just before that crosswalk (no connector
    /// turned into a virtual red light), and at the entry for a walker on a crosswalk at the entry.
    #[test]
    fn walkers_stop_the_ego_before_their_crosswalk() {
        let map = map(3);
        let claimed = BTreeMap::new();
        let (mut far, mut near) = (0, 0);
        for c in map.pieces().iter().filter(|p| p.is_connector && !p.crosswalks.is_empty()) {
            let Some(&lane) = c.prev.first() else { continue };
            let Some(&after) = c.next.first() else { continue };
            let l = map.p(lane);
            let green =
                (0..240).map(|i| i as f64 * 0.5).find(|t| map.light(c.id, *t).is_none_or(|s| s == LightState::Green));
            let Some(t) = green.filter(|_| l.length > 40.0) else { continue };
            let route = [l.block, c.block, map.p(after).block];
            let s = l.length - 25.0;
            let pose = path_pose(&map, &[lane], s, 0.0);
            for &(_, s_in, s_out) in &c.crosswalks {
                let bodies = [walker(c.baseline.interpolate((s_in + s_out) / 2.0).position())];
                let view = WorldView {
                    t,
                    map: &map,
                    ego: EgoState { pose, speed: 0.0, acceleration: 0.0 },
                    bodies: &bodies,
                    route: &route,
                    claimed: &claimed,
                };
                let Some(mut ego) = started_on(&view, lane) else { continue };
                let d = ego.decide(&view).expect("a path");
                let to_entry = l.length - (s + PACIFICA.front_length);
                let stop = d.stop.expect("the ego stops for the walker");
                if s_in > FAR_CROSSWALK {
                    assert!((stop - (to_entry + s_in - CROSSWALK_MARGIN)).abs() < 1e-6, "{stop} {to_entry} {s_in}");
                    assert_eq!(d.stop_connector, None);
                    far += 1;
                } else {
                    assert!((stop - (to_entry - STOP_MARGIN)).abs() < 1e-6, "{stop} {to_entry}");
                    assert_eq!(d.stop_connector, Some(c.id));
                    near += 1;
                }
                // Without the walker the way is free.
                let free = WorldView { bodies: &[], ..view };
                assert_eq!(ego.decide(&free).expect("a path").stop, None);
                if s_in <= FAR_CROSSWALK {
                    continue;
                }
                // Inside the connector: the front 5 m before its stop point, just past it (the ego holds), and on
                // the crosswalk.
                for (front_at, expected) in [
                    (s_in - CROSSWALK_MARGIN - 5.0, Some(5.0)),
                    (s_in - CROSSWALK_MARGIN + 0.2, Some(-0.2)),
                    (s_in + 0.5, None),
                ] {
                    let rear = front_at - PACIFICA.front_length;
                    let view =
                        WorldView { ego: EgoState { pose: path_pose(&map, &[c.id], rear, 0.0), ..view.ego }, ..view };
                    let mut inside = inside_connector(c.id, after, rear);
                    let d = inside.decide(&view).expect("a path");
                    match expected {
                        Some(e) => {
                            let stop = d.stop.expect("the ego waits inside the connector");
                            assert!((stop - e).abs() < 1e-6, "front at {front_at}: stop {stop}, expected {e}");
                            assert_eq!(d.stop_connector, None);
                        }
                        // On the crosswalk itself the walker is the corridor's business, not a stop point's.
                        None => assert_eq!(d.stop, None, "front at {front_at}"),
                    }
                }
            }
        }
        assert!(far > 0 && near > 0, "far-side {far}, entry {near} crosswalks tried");
    }

    /// A vehicle holding a conflicting connector stops the ego until its rear has left the conflict zone.
    #[test]
    fn a_claim_blocks_until_its_holder_has_left_the_conflict_zone() {
        let map = map(3);
        let mut tried = 0;
        for c in map.pieces().iter().filter(|p| p.is_connector) {
            for x in map.ego_conflicts(c.id) {
                let other = map.p(x);
                let end = map.conflict_zone_end(c.id, x);
                let length = 4.5;
                let past = end + CONFLICT_CLEAR + 0.5 + length / 2.0;
                if past > other.length {
                    continue;
                }
                let holder = |station: f64| Body {
                    id: 7,
                    kind: AgentKind::Vehicle,
                    center: other.baseline.interpolate(station).position(),
                    heading: other.baseline.interpolate(station).heading,
                    length,
                    width: 1.9,
                    velocity: Point2::default(),
                    height: 1.6,
                    pedestrian: false,
                    sidewalk: false,
                    lane: Some(x),
                };
                let claimed: BTreeMap<MapId, Vec<u32>> = [(x, vec![7])].into_iter().collect();
                let claimed_with = |bodies: &[Body]| view_at_rest(&map, bodies, &claimed).conflict_claimed(c.id);
                assert!(claimed_with(&[holder(length / 2.0)]), "entering holder");
                assert!(claimed_with(&[holder(end + CONFLICT_CLEAR - 0.3 + length / 2.0)]), "holder in the zone");
                assert!(!claimed_with(&[holder(past)]), "holder past the zone");
                assert!(claimed_with(&[]), "a holder out of sight counts");
                // The zone is where the baselines come near: just past its end they are apart.
                let p = other.baseline.interpolate((end + 0.6).min(other.length)).position();
                if end + 0.6 < other.length {
                    assert!(
                        c.baseline.project(p).point.distance(p) >= crate::simmap::EGO_CONFLICT_DISTANCE - 0.2,
                        "zone end {end}"
                    );
                }
                tried += 1;
            }
        }
        assert!(tried > 10, "{tried} conflicts tried");
    }

    /// The left-turn gap: an oncoming vehicle blocks the ego's permissive left while it would reach its
    /// crossing's conflict zone before the ego has cleared it, not when it comes later; a vehicle on the ego's
    /// own approach (beside or behind it, going straight) never does.
    #[test]
    fn oncoming_traffic_blocks_a_left_turn_within_the_gap_alone() {
        let map = map(3);
        let vehicle = |lane: MapId, station: f64, speed: f64| {
            let pose = map.p(lane).baseline.interpolate(station);
            Body {
                id: 5,
                kind: AgentKind::Vehicle,
                center: pose.position(),
                heading: pose.heading,
                length: 4.5,
                width: 1.9,
                velocity: Point2::new(speed * pose.heading.cos(), speed * pose.heading.sin()),
                height: 1.6,
                pedestrian: false,
                sidewalk: false,
                lane: Some(lane),
            }
        };
        let claimed = BTreeMap::new();
        let blocks =
            |c: MapId, bodies: &[Body]| oncoming_blocks_left(&view_at_rest(&map, bodies, &claimed), c, 2.0, 0.0, 1.0);
        let (mut oncoming, mut own) = (0, 0);
        for c in map.pieces().iter().filter(|p| p.is_connector && p.turn == Some(TurnType::Left)) {
            let own_block = map.p(c.prev[0]).block;
            for x in map.ego_conflicts(c.id) {
                let xp = map.p(x);
                let Some(&lane) = xp.prev.first() else { continue };
                let lp = map.p(lane);
                // One crossing movement from this lane (a lane that also turns right into the ego's target lane
                // needs the longer gap of that merge).
                let from_lane = lp.next.iter().filter(|n| map.ego_conflicts(c.id).any(|y| y == **n)).count();
                if !matches!(xp.turn, Some(TurnType::Straight)) || lp.length < 80.0 || from_lane != 1 {
                    continue;
                }
                if map.light(x, 0.0) == Some(LightState::Red) {
                    continue;
                }
                let speed = 10.0;
                let dist = 2.0 + map.conflict_zone_end(x, c.id) + PACIFICA.length();
                let clear = time_to_cover(dist, 0.0, LEFT_TURN_ACCEL, c.v_max.clamp(1.0, 15.0)) + LEFT_TURN_MARGIN_S;
                let zone = map.conflict_zone_start(c.id, x);
                // The vehicle's front reaches the zone after `secs` at 10 m/s.
                let at = |secs: f64| lp.length - (speed * secs - zone) - 2.25;
                if at(clear + 1.0) < 0.0 || at(clear - 1.0) > lp.length {
                    continue;
                }
                let (soon, late) = (vehicle(lane, at(clear - 1.0), speed), vehicle(lane, at(clear + 1.0), speed));
                if lp.block == own_block {
                    assert!(!blocks(c.id, &[soon]), "own approach: {} beside {}", x, c.id);
                    own += 1;
                } else {
                    assert!(blocks(c.id, &[soon]), "{} arrives 1 s before {} is clear", x, c.id);
                    assert!(!blocks(c.id, &[late]), "{} arrives 1 s after {} is clear", x, c.id);
                    oncoming += 1;
                }
            }
        }
        assert!(oncoming > 3 && own > 0, "{oncoming} oncoming, {own} own-approach crossings tried");
    }

    /// A permissive left blocked by oncoming traffic: the ego pulls forward to its wait point inside the
    /// connector while the light has at least LEFT_PULL_IN_MIN_S to run, and waits at the entry when red comes
    /// sooner; inside, it holds at the wait point until the gap opens.
    #[test]
    fn a_blocked_left_waits_inside_the_intersection_while_the_light_has_time() {
        let map = map(3);
        let claimed = BTreeMap::new();
        let (mut pulled, mut held) = (0, 0);
        for c in map.pieces().iter().filter(|p| p.is_connector && p.turn == Some(TurnType::Left)) {
            let (Some(&lane), Some(&after)) = (c.prev.first(), c.next.first()) else { continue };
            let l = map.p(lane);
            if l.length < 40.0 {
                continue;
            }
            let route = [l.block, c.block, map.p(after).block];
            let time_to_red = |t: f64| map.time_to_red(c.id, t, 30.0);
            let green = |t: f64| map.light(c.id, t) == Some(LightState::Green);
            let times: Vec<f64> = (0..400).map(|i| i as f64 * 0.5).collect();
            let (Some(&early), Some(&late)) = (
                times.iter().find(|t| green(**t) && time_to_red(**t) > LEFT_PULL_IN_MIN_S + 1.0),
                times.iter().find(|t| green(**t) && time_to_red(**t) < LEFT_PULL_IN_MIN_S - 1.0),
            ) else {
                continue;
            };
            // An oncoming straight movement that may move with the ego, and a vehicle on it 20 m before its
            // entry at 10 m/s: far too soon for the ego to turn from a stop.
            let oncoming = crossing_movements(&map, c.id).into_iter().find(|x| {
                map.p(*x).turn == Some(TurnType::Straight)
                    && map.light(*x, early) != Some(LightState::Red)
                    && map.p(map.p(*x).prev[0]).length > 40.0
            });
            let Some(x) = oncoming else { continue };
            let xl = map.p(x).prev[0];
            let xp = map.p(xl);
            let pose_x = xp.baseline.interpolate(xp.length - 22.25);
            let blocker = Body {
                id: 5,
                kind: AgentKind::Vehicle,
                center: pose_x.position(),
                heading: pose_x.heading,
                length: 4.5,
                width: 1.9,
                velocity: Point2::new(10.0 * pose_x.heading.cos(), 10.0 * pose_x.heading.sin()),
                height: 1.6,
                pedestrian: false,
                sidewalk: false,
                lane: Some(xl),
            };
            let bodies = [blocker];
            let s = l.length - 25.0;
            let to_entry = l.length - (s + PACIFICA.front_length);
            for (t, pull_in) in [(early, true), (late, false)] {
                let view = WorldView {
                    t,
                    map: &map,
                    ego: EgoState { pose: path_pose(&map, &[lane], s, 0.0), speed: 0.0, acceleration: 0.0 },
                    bodies: &bodies,
                    route: &route,
                    claimed: &claimed,
                };
                let Some(mut ego) = started_on(&view, lane) else { continue };
                let d = ego.decide(&view).expect("a path");
                if ego.path.get(1) != Some(&c.id) {
                    continue;
                }
                let stop = d.stop.expect("oncoming traffic stops the ego");
                if pull_in {
                    let w = left_wait_station(&view, c.id).expect("a wait point");
                    assert!((stop - (to_entry + w)).abs() < 1e-6, "{}: stop {stop}, wait point {w}", c.id);
                    assert_eq!(d.stop_connector, None);
                    // The wait point is where the ego's baseline first comes near the oncoming lane's.
                    let near = |st: f64| {
                        let p = c.baseline.interpolate(st).position();
                        map.p(x).baseline.project(p).point.distance(p) < crate::simmap::FOOTPRINT_CLEARANCE
                    };
                    assert!(!near(w) && (2.0..c.length).contains(&w), "{}: wait point {w}", c.id);
                    pulled += 1;
                    // Inside, 3 m before the wait point: it holds there, and goes once the vehicle is gone.
                    let rear = w - 3.0 - PACIFICA.front_length;
                    let inside_view =
                        WorldView { ego: EgoState { pose: path_pose(&map, &[c.id], rear, 0.0), ..view.ego }, ..view };
                    let mut inside = inside_connector(c.id, after, rear);
                    let d = inside.decide(&inside_view).expect("a path");
                    let stop = d.stop.expect("the ego holds inside");
                    assert!((stop - 3.0).abs() < 1e-6, "{}: inside stop {stop}", c.id);
                    let free = WorldView { bodies: &[], ..inside_view };
                    assert_eq!(inside.decide(&free).expect("a path").stop, None);
                    held += 1;
                } else {
                    assert!((stop - (to_entry - STOP_MARGIN)).abs() < 1e-6, "{}: stop {stop}", c.id);
                    assert_eq!(d.stop_connector, Some(c.id));
                }
            }
        }
        assert!(pulled > 1 && held > 1, "{pulled} pulled in, {held} held inside");
    }
}
