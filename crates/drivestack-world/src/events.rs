//! Situations staged near the ego, so that the world holds the scenes that only perception solves at a
//! configured rate ([`crate::EventConfig`]): a double-parked car or a barrier blocking the ego's lane, a slow
//! cyclist ahead, the lead vehicle braking hard, a cut-in from the next lane, a pedestrian stepping onto the
//! road away from a crosswalk (half of them from between parked cars).
//!
//! Objects and cyclists are placed beyond the recorded radius where the ego's lane allows it, so that they do
//! not appear out of nowhere in a frame; pedestrians wait at the curb until the ego comes close enough to
//! stop comfortably, then walk. Every staged event leaves the world safe for the expert: it is only set up
//! where the expert has the room to stop or a next lane to pass in.

use crate::ego::COMFORT_DECEL;
use crate::motion::{dist2, lane_change_gap, Body, EGO_ID, LANE_HALF_WIDTH};
use crate::sim::{PedMode, Pedestrian, Sim, StaticObject};
use crate::simmap::{path_pose, project};
use drivestack_scene::{AgentKind, MapId, Point2, Pose2, PACIFICA};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// What kind of event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    BlockedLane,
    Cyclist,
    LeadBraking,
    CutIn,
    StepOut,
}

/// How many events of each kind a log staged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventCounts {
    pub blocked_lane: u32,
    pub cyclist: u32,
    pub lead_braking: u32,
    pub cut_in: u32,
    pub pedestrian_step_out: u32,
}

impl EventCounts {
    /// The counts in [`KINDS`] order.
    fn by_kind(&self) -> [u32; 5] {
        [self.blocked_lane, self.cyclist, self.lead_braking, self.cut_in, self.pedestrian_step_out]
    }

    pub fn add(&mut self, o: &EventCounts) {
        self.blocked_lane += o.blocked_lane;
        self.cyclist += o.cyclist;
        self.lead_braking += o.lead_braking;
        self.cut_in += o.cut_in;
        self.pedestrian_step_out += o.pedestrian_step_out;
    }
}

/// The staged-event state of a simulation.
#[derive(Debug, Clone, Default)]
pub(crate) struct Events {
    /// Per-minute rates, in [`Kind`] order; all zero until [`Sim::configure_events`].
    rates: [f64; 5],
    min_gap_s: f64,
    /// Simulation time before which no new event starts.
    next_start: f64,
    /// When each kind is next due (drawn from an exponential with the kind's rate once the ego is placed); a
    /// due kind is attempted every step until it finds a place.
    due: Option<[f64; 5]>,
    /// Simulation time each staged pedestrian was placed (removed after a while if the ego never came).
    placed_at: Vec<(u32, f64)>,
    /// Events staged so far.
    pub counts: EventCounts,
}

const KINDS: [Kind; 5] = [Kind::BlockedLane, Kind::Cyclist, Kind::LeadBraking, Kind::CutIn, Kind::StepOut];

/// Staged objects and pedestrians are removed once the ego is this far from them (beyond the farthest
/// placement: a step-out walker at most 100 m ahead of the front bumper).
const FORGET_DISTANCE: f64 = 130.0;
/// Gap from the ego's front to a cut-in vehicle's rear (m) within which the vehicle starts its lane change.
const CUT_IN_GAP: std::ops::Range<f64> = 3.0..22.0;
/// A waiting pedestrian whom the ego never reached leaves after this many seconds.
const PED_PATIENCE_S: f64 = 40.0;

/// The ego's lane: (lane, station and lateral offset of the rear axle on it).
struct EgoLane {
    lane: MapId,
    /// The rear axle's position.
    rear: Point2,
    s: f64,
    lat: f64,
    v: f64,
}

impl Sim<'_> {
    /// Takes the event rates of the configuration.
    pub(crate) fn configure_events(&mut self, cfg: &crate::EventConfig) {
        self.events.rates = [
            cfg.blocked_lane_per_min,
            cfg.cyclist_per_min,
            cfg.lead_braking_per_min,
            cfg.cut_in_per_min,
            cfg.pedestrian_step_out_per_min,
        ];
        self.events.min_gap_s = cfg.min_gap_s;
    }

    /// Once per step: forgets staged things the ego has left behind and maybe starts a new event.
    pub(crate) fn step_events(&mut self) {
        let Some(ego) = &self.ego else { return };
        let here = ego.state.pose.position();
        let far = FORGET_DISTANCE * FORGET_DISTANCE;
        self.statics.retain(|s| !s.staged || dist2(s.pose.position(), here) < far);
        let t = self.t;
        let placed = std::mem::take(&mut self.events.placed_at);
        let mut keep = Vec::with_capacity(placed.len());
        for (id, t0) in placed {
            let Some(i) = self.peds.iter().position(|p| p.id == id) else { continue };
            let waiting = matches!(self.peds[i].mode, PedMode::StepOut { s, .. } if s == 0.0);
            if dist2(self.peds[i].pos, here) > far || (waiting && t - t0 > PED_PATIENCE_S) {
                self.peds.remove(i);
            } else {
                keep.push((id, t0));
            }
        }
        self.events.placed_at = keep;
        if self.t < self.events.next_start {
            return;
        }
        let mut due = match self.events.due {
            Some(d) => d,
            None => {
                let mut d = [f64::INFINITY; 5];
                for (k, slot) in d.iter_mut().enumerate() {
                    *slot = self.t + self.next_interval(k);
                }
                self.events.due = Some(d);
                d
            }
        };
        // The kinds that are due, the least staged in this log first (then the longest-waiting): places to
        // stage are scarcer than due events, and the kinds with the easiest conditions would otherwise take
        // most of them.
        let staged = self.events.counts.by_kind();
        let mut order: Vec<usize> = (0..KINDS.len()).filter(|k| due[*k] <= self.t).collect();
        order.sort_by(|a, b| staged[*a].cmp(&staged[*b]).then(due[*a].total_cmp(&due[*b])));
        for k in order {
            let kind = KINDS[k];
            let started = match kind {
                Kind::BlockedLane => self.stage_blocked_lane(),
                Kind::Cyclist => self.stage_cyclist(),
                Kind::LeadBraking => self.stage_lead_braking(),
                Kind::CutIn => self.stage_cut_in(),
                Kind::StepOut => self.stage_step_out(),
            };
            if started {
                let c = &mut self.events.counts;
                match kind {
                    Kind::BlockedLane => c.blocked_lane += 1,
                    Kind::Cyclist => c.cyclist += 1,
                    Kind::LeadBraking => c.lead_braking += 1,
                    Kind::CutIn => c.cut_in += 1,
                    Kind::StepOut => c.pedestrian_step_out += 1,
                }
                self.events.next_start = self.t + self.events.min_gap_s;
                due[k] = self.t + self.next_interval(k);
                self.events.due = Some(due);
                break;
            }
        }
    }

    /// Seconds to the next event of kind `k`: exponential with the kind's rate (never for a zero rate).
    fn next_interval(&mut self, k: usize) -> f64 {
        let rate = self.events.rates[k];
        if rate <= 0.0 {
            return f64::INFINITY;
        }
        let u: f64 = self.rng.random_range(1e-9..1.0);
        -u.ln() * 60.0 / rate
    }

    /// The lane of the ego's current roadblock nearest to its rear axle (none in a connector).
    fn ego_lane(&self) -> Option<EgoLane> {
        let ego = self.ego.as_ref()?;
        let rb = self.map.map.roadblock(*ego.route.get(ego.idx)?)?;
        let p = ego.state.pose.position();
        let mut best: Option<EgoLane> = None;
        for id in &rb.lane_ids {
            let q = project(self.map.p(*id), p);
            if best.as_ref().is_none_or(|b| q.lateral.abs() < b.lat.abs()) {
                best = Some(EgoLane { lane: *id, rear: p, s: q.station, lat: q.lateral, v: ego.state.speed });
            }
        }
        best.filter(|b| b.lat.abs() < 1.0)
    }

    /// Whether no vehicle, cyclist or object stands on `lane` between stations `lo` and `hi`, and nothing at
    /// all within `r` of `p`.
    fn lane_clear(&self, lane: MapId, lo: f64, hi: f64, p: Point2, r: f64) -> bool {
        let piece = self.map.p(lane);
        self.bodies().iter().filter(|b| b.id != EGO_ID).all(|b| {
            if dist2(b.center, p) < (r + b.radius()).powi(2) {
                return false;
            }
            if b.pedestrian {
                return true;
            }
            let q = project(piece, b.center);
            !(q.lateral.abs() < LANE_HALF_WIDTH + b.width / 2.0 && q.station > lo && q.station < hi)
        })
    }

    /// A double-parked car or a barrier with cones in the ego's lane ahead, on a road with a same-direction
    /// next lane to pass in.
    fn stage_blocked_lane(&mut self) -> bool {
        let Some(e) = self.ego_lane() else { return false };
        let piece = self.map.p(e.lane);
        if piece.left.is_none() && piece.right.is_none() {
            return false;
        }
        let front = e.s + PACIFICA.front_length;
        // Beyond the recorded radius where the lane is long enough, never closer than the ego can stop.
        let room = piece.length - 25.0 - front;
        let need = e.v * e.v / (2.0 * 2.5) + 2.0 * e.v + 25.0;
        if room < need.max(40.0) {
            return false;
        }
        let d = self.rng.random_range(need.max(40.0)..=room.min(95.0).max(need.max(40.0)));
        let s = front + d;
        let car = self.rng.random::<f64>() < 0.6;
        let lat = self.rng.random_range(-0.3..0.3);
        let pose = path_pose(self.map, &[e.lane], s, lat);
        if !self.lane_clear(e.lane, e.s, s + 15.0, pose.position(), 8.0) {
            return false;
        }
        if car {
            let id = self.fresh_id();
            let (length, width, height) =
                (self.rng.random_range(4.4..5.0), self.rng.random_range(1.8..2.0), self.rng.random_range(1.45..1.8));
            let heading = pose.heading + self.rng.random_range(-0.08..0.08);
            let pose = Pose2::new(pose.x, pose.y, heading);
            self.statics.push(StaticObject { id, staged: true, kind: AgentKind::Vehicle, pose, length, width, height });
        } else {
            // A barrier across the lane with a cone before it.
            let id = self.fresh_id();
            let across = Pose2::new(pose.x, pose.y, pose.heading + std::f64::consts::FRAC_PI_2);
            self.statics.push(StaticObject {
                id,
                staged: true,
                kind: AgentKind::Barrier,
                pose: across,
                length: 2.0,
                width: 0.4,
                height: 1.0,
            });
            let id = self.fresh_id();
            let cone = path_pose(self.map, &[e.lane], s - 4.0, lat);
            self.statics.push(StaticObject {
                id,
                staged: true,
                kind: AgentKind::TrafficCone,
                pose: cone,
                length: 0.4,
                width: 0.4,
                height: 0.7,
            });
        }
        true
    }

    /// A slow cyclist in the ego's lane ahead (rightmost lanes only: cyclists keep right).
    fn stage_cyclist(&mut self) -> bool {
        let Some(e) = self.ego_lane() else { return false };
        let piece = self.map.p(e.lane);
        if piece.right.is_some() || e.v < 2.0 {
            return false;
        }
        let front = e.s + PACIFICA.front_length;
        let room = piece.length - 20.0 - front;
        let need = e.v * 2.5 + 20.0;
        if room < need {
            return false;
        }
        let d = self.rng.random_range(need..=room.min(90.0).max(need));
        let s = front + d;
        let p = piece.baseline.interpolate(s).position();
        if !self.lane_clear(e.lane, e.s, s + 25.0, p, 10.0) {
            return false;
        }
        let mut veh = self.make_vehicle(e.lane, s, 0.0, true);
        veh.v = self.vehicle_v0(&veh, e.lane).min(e.v - 2.0).max(2.5);
        self.vehicles.push(veh);
        true
    }

    /// The vehicle right ahead of the ego (in its lane or the connector after it) brakes hard for a moment.
    fn stage_lead_braking(&mut self) -> bool {
        let Some(ego) = &self.ego else { return false };
        let pose = ego.state.pose;
        let v_ego = ego.state.speed;
        let front = pose.advance(PACIFICA.front_length);
        // The nearest vehicle ahead, nearly in line with the ego and heading its way.
        let mut lead: Option<(usize, f64)> = None;
        for (i, v) in self.vehicles.iter().enumerate() {
            if v.kind != AgentKind::Vehicle || v.lc.is_some() {
                continue;
            }
            let rel = front.inverse_transform_point(v.pose.position());
            let dh = drivestack_scene::geom::normalize_angle(v.pose.heading - pose.heading).abs();
            let gap = rel.x - v.length / 2.0;
            if rel.y.abs() < 1.2 && dh < 0.3 && gap > 0.0 && lead.is_none_or(|l| gap < l.1) {
                lead = Some((i, gap));
            }
        }
        let Some((i, gap)) = lead else { return false };
        let v = &self.vehicles[i];
        // Close enough to matter (5–45 m, the lead at 3 m/s or more: wider than before, which staged half as
        // many), far enough for the ego to stop behind it at 6 m/s².
        let ego_stop = v_ego * v_ego / (2.0 * 6.0);
        let lead_stop = v.v * v.v / (2.0 * 5.0);
        if !(5.0..=45.0).contains(&gap) || v.v < 3.0 || gap + lead_stop < ego_stop + 4.0 {
            return false;
        }
        let decel = self.rng.random_range(3.5..5.0);
        let until = self.t + self.rng.random_range(1.5..3.0);
        self.vehicles[i].brake = Some((decel, until));
        true
    }

    /// A vehicle in the next lane, a little ahead of the ego, moves into the ego's lane; when none is there, a
    /// slower one further ahead does so once the ego has come up behind it.
    fn stage_cut_in(&mut self) -> bool {
        let Some(e) = self.ego_lane() else { return false };
        if e.v < 2.5 {
            return false;
        }
        let piece = self.map.p(e.lane);
        let front = e.s + PACIFICA.front_length;
        let mut best: Option<(usize, f64)> = None;
        for (i, v) in self.vehicles.iter().enumerate() {
            if v.kind != AgentKind::Vehicle || v.lc.is_some() || v.cut_in.is_some() || v.brake.is_some() {
                continue;
            }
            let Some(&lane) = v.path.first() else { continue };
            if Some(lane) != piece.left && Some(lane) != piece.right {
                continue;
            }
            let q = project(piece, v.pose.position());
            let ahead = q.station - v.length / 2.0 - front;
            // Close ahead already, or further ahead and slower (the ego comes up behind it), or beside or
            // behind and faster (it overtakes the ego first): each reaches the cut-in window of `try_cut_in`.
            let fits = v.v > 3.0
                && ((2.0..CUT_IN_GAP.end).contains(&ahead)
                    || ((CUT_IN_GAP.end..60.0).contains(&ahead) && v.v < e.v - 1.0)
                    || ((-25.0..2.0).contains(&ahead) && v.v > e.v + 1.0));
            if fits && best.is_none_or(|b| ahead < b.1) {
                best = Some((i, ahead));
            }
        }
        let Some((i, _)) = best else { return self.spawn_cut_in(&e) };
        // Room on the ego's lane to finish the manoeuvre.
        let v = &self.vehicles[i];
        let q = project(piece, v.pose.position());
        if piece.length - q.station < v.v * 4.0 + 20.0 {
            return false;
        }
        self.vehicles[i].cut_in = Some((e.lane, self.t + 15.0));
        true
    }

    /// No vehicle in the next lane: one is placed there beyond the recorded radius ahead, slower than the ego,
    /// and cuts in once the ego has come up behind it.
    fn spawn_cut_in(&mut self, e: &EgoLane) -> bool {
        let piece = self.map.p(e.lane);
        let Some(next) = [piece.left, piece.right].into_iter().flatten().next() else { return false };
        let np = self.map.p(next);
        let s = project(np, e.rear).station + 72.0;
        let v = (e.v - 6.0).max(2.0);
        let closing = (e.v - v).max(1.0);
        // The ego catches up within the lane.
        if s + v * (72.0 / closing) + 40.0 > np.length.min(piece.length) {
            return false;
        }
        let p = np.baseline.interpolate(s).position();
        if !self.lane_clear(next, s - 30.0, s + 30.0, p, 12.0) {
            return false;
        }
        let mut veh = self.make_vehicle(next, s, 0.0, false);
        veh.v = v;
        veh.speed_factor = (v / np.v_max.max(1.0)).clamp(0.2, 1.0);
        veh.cut_in = Some((e.lane, self.t + 40.0));
        self.vehicles.push(veh);
        true
    }

    /// Called for a vehicle with a staged cut-in: starts the lane change once the ego's front is 3–22 m behind
    /// its rear (and the lane ahead of it is free), gives up at the deadline.
    pub(crate) fn try_cut_in(&self, veh: &crate::sim::Vehicle, bodies: &[Body]) -> Option<(MapId, f64, f64)> {
        let (lane, deadline) = veh.cut_in?;
        if self.t > deadline {
            return None;
        }
        let ego = self.ego.as_ref()?;
        let piece = self.map.p(lane);
        let q = project(piece, veh.pose.position());
        let qe = project(piece, ego.state.pose.position());
        let gap = (q.station - veh.length / 2.0) - (qe.station + PACIFICA.front_length);
        if qe.lateral.abs() > 1.0 || !CUT_IN_GAP.contains(&gap) {
            return None;
        }
        // The ego must be able to brake behind it at 4 m/s²; everybody else keeps the usual gap check.
        let dv = (ego.state.speed - veh.v).max(0.0);
        if dv * dv / (2.0 * 4.0) > gap - 2.0 {
            return None;
        }
        let others: Vec<Body> = bodies.iter().filter(|b| b.id != EGO_ID).copied().collect();
        lane_change_gap(self.map, lane, q.station, veh.length, veh.v, veh.id, veh.pose.position(), &others)?;
        Some((lane, q.station, q.lateral))
    }

    /// A pedestrian at the road's edge ahead of the ego, away from crosswalks, who walks across when the ego
    /// comes within its comfortable stopping distance (plus a margin); half of the time from between two
    /// parked cars.
    fn stage_step_out(&mut self) -> bool {
        let Some(e) = self.ego_lane() else { return false };
        let map = self.map;
        let Some(rb) = map.map.lane(e.lane).and_then(|l| map.map.roadblock(l.roadblock_id)) else { return false };
        // The rightmost lane of the roadblock: the curb is to its right.
        let Some(&right) = rb.lane_ids.iter().find(|id| map.p(**id).right.is_none()) else { return false };
        let rp = map.p(right);
        let qr = project(rp, e.rear);
        let front = qr.station + PACIFICA.front_length;
        // Far enough that the pedestrian waits at the curb for a while before the ego triggers the walk.
        let lo = (step_out_trigger(e.v) + 5.0).max(30.0);
        let hi = (rp.length - 15.0 - front).min(100.0);
        if hi < lo {
            return false;
        }
        let d = self.rng.random_range(lo..=hi);
        let s = front + d;
        let edge = path_pose(map, &[right], s, -(LANE_HALF_WIDTH + 0.6));
        let from = edge.position();
        if map
            .crosswalks
            .iter()
            .any(|c| c.polygon.contains(from) || c.polygon.contains(from + edge.direction().perp() * 6.0))
        {
            return false;
        }
        if !self.lane_clear(right, s - 12.0, s + 12.0, from, 6.0) {
            return false;
        }
        let dir = edge.direction().perp();
        let len = rb.lane_ids.len() as f64 * 2.0 * LANE_HALF_WIDTH + 1.2;
        let id = self.fresh_id();
        let speed = self.rng.random_range(1.2..1.7);
        self.peds.push(Pedestrian {
            id,
            mode: PedMode::StepOut { from, dir, len, s: 0.0 },
            speed,
            pos: from,
            heading: dir.angle(),
            vel: Point2::default(),
        });
        self.events.placed_at.push((id, self.t));
        if self.rng.random::<bool>() {
            // Two cars parked at the curb, the pedestrian in the gap between them.
            for ds in [-3.6, 3.6] {
                let pose = path_pose(map, &[right], s + ds, -(LANE_HALF_WIDTH + 1.4));
                let id = self.fresh_id();
                let (length, width, height) = (4.5, 1.85, 1.6);
                self.statics.push(StaticObject {
                    id,
                    staged: true,
                    kind: AgentKind::Vehicle,
                    pose,
                    length,
                    width,
                    height,
                });
            }
        }
        true
    }

    /// Whether a waiting step-out pedestrian at `from` should start walking: the ego's front is within its
    /// comfortable stopping distance plus a margin, and no other vehicle is about to pass.
    pub(crate) fn step_out_go(&self, from: Point2, dir: Point2, bodies: &[Body]) -> bool {
        let Some(ego) = &self.ego else { return false };
        let pose = ego.state.pose;
        let front = pose.advance(PACIFICA.front_length).position();
        let along = (from - front).dot(pose.direction());
        let v = ego.state.speed;
        // Within the trigger distance, as long as the ego can still stop comfortably before the walker's line.
        if along > step_out_trigger(v) || along < v * v / (2.0 * COMFORT_DECEL) + 6.0 {
            return false;
        }
        // Other vehicles near the crossing line must be able to stop comfortably too (they see the walker in
        // their corridor, as the ego does).
        bodies.iter().filter(|b| b.lane.is_some()).all(|b| {
            let rel = b.center - from;
            let across = rel.dot(dir);
            let lon = rel.dot(dir.perp());
            let vb = b.velocity.norm();
            let toward = b.velocity.dot(rel) < 0.0;
            let reach = b.length / 2.0 + if toward { vb * vb / (2.0 * COMFORT_DECEL) + vb * 0.5 + 4.0 } else { 3.0 };
            !(across > -3.0 && across < 16.0 && lon.abs() < reach)
        })
    }
}

/// Distance of the ego's front bumper (along its heading) at which a waiting step-out pedestrian starts to walk:
/// the ego's stopping distance at 2 m/s² after 1.5 s, plus 10 m, within [20, 85] m (IDM brakes harder than
/// the constant deceleration it would need, so the margin is generous).
fn step_out_trigger(v: f64) -> f64 {
    (v * v / (2.0 * 2.0) + 1.5 * v + 10.0).clamp(20.0, 85.0)
}
