//! The 10 Hz simulation: the world state, one step of it, the ego's route and the safety counters.

use crate::ego::{EgoDriver, EgoState, WorldView};
use crate::motion::{Body, Idm, EGO_ID};
use crate::simmap::{project, SimMap};
use drivestack_scene::geom::segments_intersect;
use drivestack_scene::map::DrivableKind;
use drivestack_scene::{AgentKind, LightState, MapId, Point2, Pose2, PACIFICA};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// Simulation step, seconds (10 Hz).
pub const DT: f64 = 0.1;

/// Safety counters of one log's 10 Hz simulation (from the ego's placement on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Violations {
    /// Contacts of the ego's footprint with another body (counted when a contact begins).
    pub ego_collisions: u32,
    /// Steps at which a corner of the ego's footprint lay outside the drivable area.
    pub ego_off_drivable: u32,
    /// Times the ego's front bumper crossed into a lane connector whose light was red.
    pub ego_red_light_entries: u32,
    /// Contacts between two other bodies, at least one of them a simulated vehicle or cyclist (counted when a
    /// contact begins).
    pub agent_collisions: u32,
}

impl Violations {
    pub fn add(&mut self, o: &Violations) {
        self.ego_collisions += o.ego_collisions;
        self.ego_off_drivable += o.ego_off_drivable;
        self.ego_red_light_entries += o.ego_red_light_entries;
        self.agent_collisions += o.agent_collisions;
    }
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct LaneChange {
    pub lat0: f64,
    pub elapsed: f64,
    pub duration: f64,
}

/// A vehicle or cyclist driving along lane paths.
#[derive(Debug, Clone)]
pub(crate) struct Vehicle {
    pub id: u32,
    pub kind: AgentKind,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    /// Pieces ahead; the box centre is at station `s` of `path[0]`, `lat` to the left.
    pub path: Vec<MapId>,
    pub s: f64,
    pub lat: f64,
    pub lc: Option<LaneChange>,
    pub v: f64,
    pub a: f64,
    /// Desired speed as a fraction of the piece's limit.
    pub speed_factor: f64,
    /// Connectors it holds.
    pub claims: Vec<MapId>,
    pub lc_cooldown: f64,
    pub idm: Idm,
    pub pose: Pose2,
    /// A staged hard brake: (deceleration m/s², simulation time it ends).
    pub brake: Option<(f64, f64)>,
    /// A staged cut-in: the lane it moves into (the ego's) and the simulation time it starts.
    pub cut_in: Option<(MapId, f64)>,
}

/// What a pedestrian does.
#[derive(Debug, Clone, Copy)]
pub(crate) enum PedMode {
    /// Walks a sidewalk path back and forth.
    Sidewalk { path: usize, s: f64, dir: f64 },
    /// Crosses one crosswalk back and forth, waiting at the curb in between.
    Crosser { cw: usize, forward: bool, s: f64, crossing: bool, wait: f64 },
    /// A staged step-out: walks from `from` along `dir` for `len` metres across the road away from any
    /// crosswalk (waiting while a vehicle stands right in its way), then leaves the world.
    StepOut { from: Point2, dir: Point2, len: f64, s: f64 },
}

#[derive(Debug, Clone)]
pub(crate) struct Pedestrian {
    pub id: u32,
    pub mode: PedMode,
    pub speed: f64,
    pub pos: Point2,
    pub heading: f64,
    pub vel: Point2,
}

#[derive(Debug, Clone)]
pub(crate) struct StaticObject {
    pub id: u32,
    /// Placed by a staged event (removed once the ego is far from it).
    pub staged: bool,
    pub kind: AgentKind,
    pub pose: Pose2,
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

/// The ego, its driver and its route.
pub(crate) struct EgoRun {
    pub driver: Box<dyn EgoDriver>,
    pub state: EgoState,
    /// Roadblock / roadblock-connector ids; the ego is in `route[idx]`.
    pub route: Vec<MapId>,
    pub idx: usize,
    /// Heading change over the last step, rad/s.
    pub yaw_rate: f64,
    off_route_steps: u32,
    /// Crossings of connector entries awaiting resolution: (steps left, candidates with their red flag).
    pending: Vec<(u32, Vec<(MapId, bool)>)>,
    prev_front: Point2,
}

/// Which connectors the ego may enter soon: other vehicles do not claim connectors that conflict with them.
#[derive(Debug, Clone, Default)]
pub(crate) struct EgoIntent {
    pub active: bool,
    pub connectors: Vec<MapId>,
    /// The roadblock the ego drives in (vehicles there are beside or ahead of it and never wait for it).
    pub roadblock: Option<MapId>,
    /// Connectors under the ego's footprint now.
    pub entered: Vec<MapId>,
}

/// A vehicle about to reach a connector: (connector, seconds until its front reaches the entry).
pub(crate) type Approach = (MapId, f64);

pub(crate) struct Sim<'m> {
    pub map: &'m SimMap,
    pub t: f64,
    pub rng: ChaCha8Rng,
    pub vehicles: Vec<Vehicle>,
    pub peds: Vec<Pedestrian>,
    pub statics: Vec<StaticObject>,
    /// Connector → ids of the vehicles holding it.
    pub claims: BTreeMap<MapId, Vec<u32>>,
    pub next_id: u32,
    pub ego: Option<EgoRun>,
    pub violations: Violations,
    contacts: BTreeSet<(u32, u32)>,
    pub target_vehicles: usize,
    pub target_cyclists: usize,
    pub speed_spread: f64,
    /// Connector entry lines (connector, left end, right end, heading).
    entries: Vec<(MapId, Point2, Point2, f64)>,
    /// Staged situations near the ego.
    pub events: crate::events::Events,
}

impl<'m> Sim<'m> {
    pub fn new(map: &'m SimMap, rng: ChaCha8Rng) -> Self {
        let entries = map
            .pieces()
            .iter()
            .filter(|p| p.is_connector)
            .map(|p| {
                let pose = p.baseline.interpolate(0.0);
                let n = pose.direction().perp();
                let c = pose.position();
                (p.id, c + n * 1.9, c - n * 1.9, pose.heading)
            })
            .collect();
        Self {
            map,
            t: 0.0,
            rng,
            vehicles: Vec::new(),
            peds: Vec::new(),
            statics: Vec::new(),
            claims: BTreeMap::new(),
            next_id: 1,
            ego: None,
            violations: Violations::default(),
            contacts: BTreeSet::new(),
            target_vehicles: 0,
            target_cyclists: 0,
            speed_spread: 0.25,
            entries,
            events: crate::events::Events::default(),
        }
    }

    pub fn fresh_id(&mut self) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Every body of the world; the ego first when present.
    pub fn bodies(&self) -> Vec<Body> {
        let mut out = Vec::with_capacity(1 + self.vehicles.len() + self.peds.len() + self.statics.len());
        if let Some(e) = &self.ego {
            out.push(ego_body(&e.state));
        }
        out.extend(self.vehicles.iter().map(vehicle_body));
        out.extend(self.peds.iter().map(|p| Body {
            id: p.id,
            kind: AgentKind::Pedestrian,
            center: p.pos,
            heading: p.heading,
            length: 0.7,
            width: 0.7,
            height: 1.75,
            velocity: p.vel,
            pedestrian: true,
            sidewalk: matches!(p.mode, PedMode::Sidewalk { .. }),
            lane: None,
        }));
        out.extend(self.statics.iter().map(|s| Body {
            id: s.id,
            kind: s.kind,
            center: s.pose.position(),
            heading: s.pose.heading,
            length: s.length,
            width: s.width,
            height: s.height,
            velocity: Point2::default(),
            pedestrian: false,
            sidewalk: false,
            lane: None,
        }));
        out
    }

    /// One 10 Hz step.
    pub fn step(&mut self) {
        let mut bodies = self.bodies();
        let intent = self.ego_intent();
        let ego_offset = usize::from(self.ego.is_some());
        if let Some(mut ego) = self.ego.take() {
            let view = WorldView {
                t: self.t,
                map: self.map,
                ego: ego.state,
                bodies: &bodies[1..],
                route: &ego.route[ego.idx.min(ego.route.len())..],
                claimed: &self.claims,
            };
            let next = ego.driver.step(&view, DT);
            ego.yaw_rate = drivestack_scene::geom::normalize_angle(next.pose.heading - ego.state.pose.heading) / DT;
            ego.state = next;
            bodies[0] = ego_body(&next);
            self.ego = Some(ego);
        }
        let approaches = self.approaches();
        for i in 0..self.vehicles.len() {
            self.step_vehicle(i, &mut bodies, ego_offset + i, &intent, &approaches);
        }
        self.step_pedestrians(&bodies);
        self.t += DT;
        self.step_events();
        self.vehicles.retain(|v| !v.path.is_empty());
        self.spawn_vehicles();
        self.check_contacts();
        self.track_ego();
    }

    fn approaches(&self) -> Vec<Approach> {
        let map = self.map;
        self.vehicles
            .iter()
            .filter(|v| v.path.len() >= 2 && !map.p(v.path[0]).is_connector)
            .map(|v| {
                let d = map.p(v.path[0]).length - (v.s + v.length / 2.0);
                (v.path[1], d.max(0.0) / v.v.max(0.5))
            })
            .collect()
    }

    /// What the ego may enter soon (see [`EgoIntent`]).
    fn ego_intent(&self) -> EgoIntent {
        let Some(ego) = &self.ego else { return EgoIntent::default() };
        let map = self.map;
        let pose = ego.state.pose;
        let fp = PACIFICA.footprint(pose);
        let mut connectors: BTreeSet<MapId> = BTreeSet::new();
        let mut entered: BTreeSet<MapId> = BTreeSet::new();
        let mut active = false;
        // Connectors under the footprint.
        for p in fp.corners().into_iter().chain([fp.center.position(), pose.position()]) {
            for o in map.map.drivable_index().containing(p) {
                if o.key.0 == DrivableKind::LaneConnector {
                    connectors.insert(o.key.1);
                    entered.insert(o.key.1);
                    active = true;
                }
            }
        }
        let block = ego.route.get(ego.idx).copied();
        if let Some(rbc) = block.and_then(|b| map.map.roadblock_connector(b)) {
            connectors.extend(rbc.lane_connector_ids.iter().copied());
            active = true;
        }
        if let Some(rb) = block.and_then(|b| map.map.roadblock(b)) {
            let mut best: Option<(f64, f64)> = None;
            for id in &rb.lane_ids {
                let q = project(map.p(*id), pose.position());
                if best.is_none_or(|b| q.lateral.abs() < b.0) {
                    best = Some((q.lateral.abs(), map.p(*id).length - q.station - PACIFICA.front_length));
                }
            }
            let to_end = best.map_or(f64::INFINITY, |b| b.1);
            let mut next: Vec<MapId> = Vec::new();
            for id in &rb.lane_ids {
                next.extend(map.p(*id).next.iter().copied());
            }
            if to_end < 50.0 {
                let go = next.iter().any(|c| map.light(*c, self.t) != Some(LightState::Red));
                active |= go;
            }
            connectors.extend(next);
        }
        let roadblock = block.filter(|b| map.map.roadblock(*b).is_some());
        EgoIntent {
            active,
            connectors: connectors.into_iter().collect(),
            roadblock,
            entered: entered.into_iter().collect(),
        }
    }

    /// Collision and drivable-area counters, and the red-light check of the ego's front bumper.
    fn check_contacts(&mut self) {
        let bodies = self.bodies();
        let mut now: BTreeSet<(u32, u32)> = BTreeSet::new();
        for i in 0..bodies.len() {
            let a = &bodies[i];
            let ra = a.radius();
            let ba = a.oriented_box();
            for b in &bodies[i + 1..] {
                // Only contacts with a moving vehicle or cyclist (or the ego) count: pedestrians pass each other.
                let driven = |x: &Body| x.id == EGO_ID || x.lane.is_some();
                if !driven(a) && !driven(b) {
                    continue;
                }
                let r = ra + b.radius();
                if crate::motion::dist2(a.center, b.center) > r * r {
                    continue;
                }
                if ba.intersects(&b.oriented_box()) {
                    now.insert((a.id.min(b.id), a.id.max(b.id)));
                }
            }
        }
        for pair in now.difference(&self.contacts) {
            if pair.0 == EGO_ID {
                self.violations.ego_collisions += 1;
            } else {
                self.violations.agent_collisions += 1;
            }
        }
        self.contacts = now;
        let map = self.map;
        let t_prev = self.t - DT;
        let Some(ego) = self.ego.as_mut() else { return };
        let fp = PACIFICA.footprint(ego.state.pose);
        if !fp.corners().iter().all(|c| map.map.is_drivable(*c)) {
            self.violations.ego_off_drivable += 1;
        }
        let front = ego.state.pose.advance(PACIFICA.front_length).position();
        let mut crossed: Vec<(MapId, bool)> = Vec::new();
        for (id, l, r, h) in &self.entries {
            if l.distance(front) > 8.0 {
                continue;
            }
            let forward = (front - ego.prev_front).dot(Point2::from_angle(*h)) > 0.0;
            if forward && segments_intersect(ego.prev_front, front, *l, *r) {
                crossed.push((*id, map.light(*id, t_prev) == Some(LightState::Red)));
            }
        }
        if !crossed.is_empty() {
            ego.pending.push((10, crossed));
        }
        ego.prev_front = front;
        let mut resolved = Vec::new();
        for p in &mut ego.pending {
            p.0 = p.0.saturating_sub(1);
            if p.0 == 0 {
                resolved.push(p.1.clone());
            }
        }
        ego.pending.retain(|p| p.0 > 0);
        for cands in resolved {
            // The connector the ego followed: the one whose baseline its front bumper is closest to.
            let best = cands.iter().min_by(|a, b| {
                let da = map.p(a.0).baseline.project(front).point.distance(front);
                let db = map.p(b.0).baseline.project(front).point.distance(front);
                da.total_cmp(&db)
            });
            if best.is_some_and(|b| b.1) {
                self.violations.ego_red_light_entries += 1;
            }
        }
    }

    /// Places the ego with a driver and a route.
    pub fn place_ego(&mut self, driver: Box<dyn EgoDriver>, state: EgoState, route: Vec<MapId>) {
        let prev_front = state.pose.advance(PACIFICA.front_length).position();
        self.ego = Some(EgoRun {
            driver,
            state,
            route,
            idx: 0,
            yaw_rate: 0.0,
            off_route_steps: 0,
            pending: Vec::new(),
            prev_front,
        });
    }

    fn block_contains(&self, block: MapId, p: Point2) -> bool {
        let m = &self.map.map;
        if let Some(rb) = m.roadblock(block) {
            return rb.polygon.contains(p);
        }
        if let Some(rbc) = m.roadblock_connector(block) {
            return rbc.polygon.contains(p)
                || rbc.lane_connector_ids.iter().any(|c| m.connector(*c).is_some_and(|c| c.polygon.contains(p)));
        }
        false
    }

    /// Advances the ego's position on its route; reroutes when it has left it.
    fn track_ego(&mut self) {
        let Some(ego) = &self.ego else { return };
        let p = ego.state.pose.position();
        let (idx, len) = (ego.idx, ego.route.len());
        let mut new_idx = idx;
        for k in (idx + 1)..(idx + 3).min(len) {
            if self.block_contains(ego.route[k], p) {
                new_idx = k;
            }
        }
        let on_route = new_idx != idx || (idx < len && self.block_contains(ego.route[idx], p));
        let heading = ego.state.pose.heading;
        let reroute = if on_route {
            None
        } else {
            // The lane or connector under the rear axle that points the ego's way.
            let map = self.map;
            map.map
                .drivable_index()
                .containing(p)
                .filter(|o| matches!(o.key.0, DrivableKind::Lane | DrivableKind::LaneConnector))
                .filter(|o| {
                    let q = map.p(o.key.1).baseline.project(p);
                    drivestack_scene::geom::normalize_angle(q.heading - heading).abs() < 0.6
                })
                .map(|o| o.key.1)
                .min()
        };
        let ego = self.ego.as_mut().expect("checked above");
        ego.idx = new_idx;
        if on_route {
            ego.off_route_steps = 0;
            return;
        }
        ego.off_route_steps += 1;
        if ego.off_route_steps < 5 {
            return;
        }
        if let Some(piece) = reroute {
            let map = self.map;
            let block = map.p(piece).block;
            let mut route = vec![block];
            if let Some(rbc) = map.map.roadblock_connector(block) {
                route.push(rbc.to_roadblock);
            }
            ego.route = route;
            ego.idx = 0;
            ego.off_route_steps = 0;
        }
    }

    /// Remaining length of the ego's route ahead of its front bumper (infinite when unknown).
    pub fn ego_route_left(&self) -> f64 {
        let Some(ego) = &self.ego else { return f64::INFINITY };
        let map = self.map;
        let p = ego.state.pose.position();
        let mut left = 0.0;
        let mut first = true;
        for b in ego.route.iter().skip(ego.idx) {
            let lanes: Vec<MapId> = if let Some(rb) = map.map.roadblock(*b) {
                rb.lane_ids.clone()
            } else if let Some(rbc) = map.map.roadblock_connector(*b) {
                rbc.lane_connector_ids.clone()
            } else {
                continue;
            };
            if first {
                let mut best: Option<(f64, f64)> = None;
                for id in &lanes {
                    let q = project(map.p(*id), p);
                    if best.is_none_or(|x| q.lateral.abs() < x.0) {
                        best = Some((q.lateral.abs(), map.p(*id).length - q.station));
                    }
                }
                left += best.map_or(0.0, |b| b.1);
                first = false;
            } else {
                left += lanes.iter().map(|id| map.p(*id).length).fold(f64::INFINITY, f64::min);
            }
        }
        left - PACIFICA.front_length
    }
}

pub(crate) fn ego_body(s: &EgoState) -> Body {
    let c = s.pose.advance(PACIFICA.rear_axle_to_center());
    Body {
        id: EGO_ID,
        kind: AgentKind::Vehicle,
        center: c.position(),
        heading: c.heading,
        length: PACIFICA.length(),
        width: PACIFICA.width,
        height: PACIFICA.height,
        velocity: s.pose.direction() * s.speed,
        pedestrian: false,
        sidewalk: false,
        lane: None,
    }
}

pub(crate) fn vehicle_body(v: &Vehicle) -> Body {
    Body {
        id: v.id,
        kind: v.kind,
        center: v.pose.position(),
        heading: v.pose.heading,
        length: v.length,
        width: v.width,
        height: v.height,
        velocity: v.pose.direction() * v.v,
        pedestrian: false,
        sidewalk: false,
        lane: v.path.first().copied(),
    }
}
