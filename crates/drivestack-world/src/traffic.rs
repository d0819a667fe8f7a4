//! Traffic: vehicles and cyclists (IDM along lane paths, lane changes with gap checks, red lights, yielding
//! through connector claims), pedestrians (sidewalks, crosswalks when walking is allowed and no vehicle is about
//! to pass) and static objects (parked cars, cones, barriers, signs).

use crate::motion::{lane_change_gap, nearest_in_corridor, smoothstep, smoothstep_rate, Body, Corridor, Idm, EGO_ID};
use crate::sim::{vehicle_body, Approach, EgoIntent, LaneChange, PedMode, Pedestrian, Sim, StaticObject, Vehicle, DT};
use crate::simmap::{path_pose, project, remaining};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::map::TurnType;
use drivestack_scene::{AgentKind, LightState, MapId, Point2, Pose2, PACIFICA};
use rand::Rng;

const CAR_IDM: Idm = Idm { a_max: 1.5, b: 2.0, headway: 1.2, s0: 2.0 };
const BIKE_IDM: Idm = Idm { a_max: 1.0, b: 1.5, headway: 1.0, s0: 1.5 };
/// Distance a vehicle without a claim keeps its front bumper before a connector's entry.
const STOP_MARGIN: f64 = 1.0;
/// Speed (m/s) from which a lane change runs at its planned duration; slower, it stretches in proportion (see
/// `step`), so that its peak lateral speed (about 1.3 m/s at full pace for a 3.5 m change in 4 s) stays within
/// 15° of the direction of travel.
const LANE_CHANGE_FULL_SPEED: f64 = 5.0;

fn turn_rank(t: Option<TurnType>) -> u8 {
    match t {
        Some(TurnType::Left) => 1,
        _ => 2,
    }
}

impl Sim<'_> {
    /// A new vehicle (or cyclist) on `lane` with its centre at station `s`.
    pub(crate) fn make_vehicle(&mut self, lane: MapId, s: f64, v: f64, cyclist: bool) -> Vehicle {
        let id = self.fresh_id();
        let (length, width, height, factor, idm, kind) = if cyclist {
            (1.8, 0.7, 1.7, self.rng.random_range(0.35..0.5), BIKE_IDM, AgentKind::Bicycle)
        } else {
            let big = self.rng.random::<f64>() < 0.12;
            let (l, w, h) = if big {
                (self.rng.random_range(6.5..8.5), 2.5, 3.0)
            } else {
                (self.rng.random_range(4.3..5.2), self.rng.random_range(1.8..2.05), self.rng.random_range(1.45..1.9))
            };
            let f = self.rng.random_range((1.0 - self.speed_spread)..=1.0);
            (l, w, h, f, CAR_IDM, AgentKind::Vehicle)
        };
        let mut veh = Vehicle {
            id,
            kind,
            length,
            width,
            height,
            path: vec![lane],
            s,
            lat: 0.0,
            lc: None,
            v,
            a: 0.0,
            speed_factor: factor,
            claims: Vec::new(),
            lc_cooldown: 5.0,
            idm,
            pose: Pose2::IDENTITY,
            brake: None,
            cut_in: None,
        };
        self.extend_path(&mut veh);
        veh.pose = path_pose(self.map, &veh.path, veh.s, 0.0);
        veh
    }

    /// Keeps at least 150 m of path ahead, choosing successors at random (cyclists keep to the right).
    fn extend_path(&mut self, veh: &mut Vehicle) {
        let map = self.map;
        while remaining(map, &veh.path, veh.s) < 150.0 {
            let last = map.p(*veh.path.last().expect("paths are never empty here"));
            let options: Vec<MapId> = last
                .next
                .iter()
                .copied()
                .filter(|c| {
                    veh.kind != AgentKind::Bicycle || {
                        let p = map.p(*c);
                        p.turn != Some(TurnType::Left) && p.next.first().is_none_or(|l| map.p(*l).right.is_none())
                    }
                })
                .collect();
            let options = if options.is_empty() { last.next.clone() } else { options };
            if options.is_empty() {
                break;
            }
            let pick = options[self.rng.random_range(0..options.len())];
            veh.path.push(pick);
        }
    }

    pub(crate) fn vehicle_v0(&self, veh: &Vehicle, piece: MapId) -> f64 {
        let vmax = self.map.p(piece).v_max;
        if veh.kind == AgentKind::Bicycle {
            (vmax.min(13.0) * veh.speed_factor).min(6.0)
        } else {
            vmax * veh.speed_factor
        }
    }

    /// Whether `veh` may enter connector `c` now (its front is `d_end` before the entry); the error says why not.
    fn can_claim(
        &self,
        veh: &Vehicle,
        c: MapId,
        d_end: f64,
        intent: &EgoIntent,
        approaches: &[Approach],
        bodies: &[Body],
    ) -> Result<(), &'static str> {
        let map = self.map;
        let piece = map.p(c);
        let v = veh.v;
        match map.light(c, self.t) {
            Some(LightState::Red) => return Err("red"),
            Some(LightState::Yellow) => {
                let clear = (d_end.max(0.0) + piece.length + veh.length) / v.max(1.0);
                if clear > map.time_to_red(c, self.t, 10.0) - 0.5 {
                    return Err("yellow");
                }
            }
            _ => {}
        }
        let conflicts = map.conflicts(c);
        if conflicts.iter().any(|o| self.claims.get(o).is_some_and(|h| h.iter().any(|id| *id != veh.id))) {
            return Err("claimed");
        }
        // The ego may enter a conflicting connector soon: let it go first.
        let beside_ego = intent.roadblock.is_some_and(|rb| map.p(veh.path[0]).block == rb);
        // Except that oncoming straight and right movements keep their right of way over the ego's permissive
        // left turn until the ego has entered it (the ego waits for them, see the expert's left-turn rule).
        let ego_yields = |e: MapId| {
            map.p(e).turn == Some(TurnType::Left)
                && matches!(piece.turn, Some(TurnType::Straight) | Some(TurnType::Right))
                && !intent.entered.contains(&e)
        };
        if intent.active
            && !beside_ego
            && intent.connectors.iter().any(|e| map.ego_conflicts(*e).any(|x| x == c) && !ego_yields(*e))
        {
            return Err("ego");
        }
        // Yield to higher-ranked movements that arrive soon.
        let rank = turn_rank(piece.turn);
        for (oc, eta) in approaches {
            if *eta < 4.5 && conflicts.contains(oc) && turn_rank(map.p(*oc).turn) > rank {
                let green = map.light(*oc, self.t) != Some(LightState::Red);
                if green {
                    return Err("rank");
                }
            }
        }
        // Walkers on a crosswalk the connector crosses.
        for (cw, _, _) in &piece.crosswalks {
            let busy =
                self.peds.iter().any(|p| matches!(p.mode, PedMode::Crosser { cw: k, crossing: true, .. } if k == *cw));
            if busy {
                return Err("walkers");
            }
        }
        // Room behind the connector's end, so that it does not block the intersection.
        if let Some(&exit) = piece.next.first() {
            let ep = map.p(exit);
            let start = ep.baseline.first().unwrap_or_default();
            for b in bodies {
                if b.id == veh.id || b.pedestrian || crate::motion::dist2(b.center, start) > (veh.length + 25.0).powi(2)
                {
                    continue;
                }
                let q = project(ep, b.center);
                if q.lateral.abs() < 2.0
                    && q.station > -3.0
                    && q.station - b.length / 2.0 < veh.length + 4.0
                    && b.velocity.norm() < 3.0
                {
                    return Err("exit");
                }
            }
        }
        Ok(())
    }

    pub(crate) fn step_vehicle(
        &mut self,
        i: usize,
        bodies: &mut [Body],
        body_index: usize,
        intent: &EgoIntent,
        approaches: &[Approach],
    ) {
        let map = self.map;
        let mut veh = self.vehicles[i].clone();
        self.extend_path(&mut veh);
        let origin = veh.pose.position();
        let v = veh.v;
        // On a curve the box's front and rear corners leave the baseline on the outside by about (L/2)²/(2R)
        // (`reach`).
        let hw = veh.width / 2.0 + 0.4;
        let corridor = |veh: &Vehicle| Corridor {
            front: veh.s + veh.length / 2.0,
            rear: veh.s - veh.length / 2.0,
            lookahead: (veh.v * 4.0 + 25.0).clamp(30.0, 80.0),
            lat_lo: veh.lat.min(0.0) - hw,
            lat_hi: veh.lat.max(0.0) + hw,
            reach: veh.length / 2.0,
        };
        let mut hit = nearest_in_corridor(map, &veh.path, &corridor(&veh), veh.id, bodies.iter(), origin);
        let v0 = self.vehicle_v0(&veh, veh.path[0]);
        veh.lc_cooldown -= DT;

        // A staged cut-in into the ego's lane.
        if veh.cut_in.is_some() && veh.lc.is_none() {
            if let Some((lane, s, lat)) = self.try_cut_in(&veh, bodies) {
                veh.path = vec![lane];
                veh.s = s;
                veh.lat = lat;
                let duration = self.rng.random_range(2.5..3.5);
                veh.lc = Some(LaneChange { lat0: lat, elapsed: 0.0, duration });
                veh.lc_cooldown = 10.0;
                veh.cut_in = None;
                self.extend_path(&mut veh);
                for c in veh.claims.drain(..) {
                    release(&mut self.claims, c, veh.id);
                }
                bodies[body_index].lane = Some(lane);
                hit = nearest_in_corridor(map, &veh.path, &corridor(&veh), veh.id, bodies.iter(), origin);
            } else if veh.cut_in.is_some_and(|(_, deadline)| self.t > deadline) {
                veh.cut_in = None;
            }
        }

        // Overtaking lane change.
        let here = map.p(veh.path[0]);
        if veh.kind == AgentKind::Vehicle
            && veh.lc.is_none()
            && veh.cut_in.is_none()
            && veh.lc_cooldown <= 0.0
            && !here.is_connector
            && v > 4.0
        {
            let to_end = here.length - (veh.s + veh.length / 2.0);
            let slow_leader = hit.is_some_and(|h| h.gap < 40.0 && h.speed < v0 - 3.0);
            if slow_leader && to_end > v * 4.5 + 25.0 && veh.s > 5.0 && self.rng.random::<f64>() < 0.08 {
                let gap_now = hit.map_or(f64::INFINITY, |h| h.gap);
                for n in [here.left, here.right].into_iter().flatten() {
                    let q = project(map.p(n), origin);
                    if let Some(lead) = lane_change_gap(map, n, q.station, veh.length, v, veh.id, origin, bodies) {
                        if lead > gap_now + 15.0 {
                            veh.path = vec![n];
                            veh.s = q.station;
                            veh.lat = q.lateral;
                            veh.lc = Some(LaneChange { lat0: q.lateral, elapsed: 0.0, duration: 4.0 });
                            veh.lc_cooldown = 10.0;
                            self.extend_path(&mut veh);
                            for c in veh.claims.drain(..) {
                                release(&mut self.claims, c, veh.id);
                            }
                            bodies[body_index].lane = Some(n);
                            hit = nearest_in_corridor(map, &veh.path, &corridor(&veh), veh.id, bodies.iter(), origin);
                            break;
                        }
                    }
                }
            }
        }

        // Intersection entry: claims, red and yellow lights.
        let mut stop: Option<f64> = None;
        if veh.path.len() >= 2 && !map.p(veh.path[0]).is_connector {
            let c = veh.path[1];
            let d_end = map.p(veh.path[0]).length - (veh.s + veh.length / 2.0);
            if d_end > -0.05 {
                if veh.claims.contains(&c) {
                    let can_stop = d_end > v * v / (2.0 * 3.0) + 0.5;
                    let abort = match map.light(c, self.t) {
                        Some(LightState::Red) => true,
                        Some(LightState::Yellow) => can_stop,
                        _ => false,
                    };
                    if abort {
                        veh.claims.retain(|x| *x != c);
                        release(&mut self.claims, c, veh.id);
                    }
                } else if d_end < v * v / (2.0 * 2.5) + 10.0
                    && self.can_claim(&veh, c, d_end, intent, approaches, bodies).is_ok()
                {
                    veh.claims.push(c);
                    self.claims.entry(c).or_default().push(veh.id);
                }
                if !veh.claims.contains(&c) {
                    stop = Some(d_end - STOP_MARGIN);
                }
            }
        }

        // Curves ahead.
        let mut a_curve = f64::INFINITY;
        let mut off = map.p(veh.path[0]).length - (veh.s + veh.length / 2.0);
        for id in veh.path.iter().skip(1) {
            if off > 80.0 {
                break;
            }
            let vt = self.vehicle_v0(&veh, *id);
            if vt < v {
                a_curve = a_curve.min((vt * vt - v * v) / (2.0 * off.max(1.0)));
            }
            off += map.p(*id).length;
        }
        let leader = match (hit, stop) {
            (Some(h), Some(s)) if s < h.gap => Some((s.max(0.0), 0.0)),
            (Some(h), _) => Some((h.gap, h.speed)),
            (None, Some(s)) => Some((s.max(0.0), 0.0)),
            (None, None) => None,
        };
        let mut a = veh.idm.accel(v, v0, leader).min(a_curve.max(-3.0)).clamp(-8.0, veh.idm.a_max);
        // A staged hard brake.
        if let Some((decel, until)) = veh.brake {
            if self.t < until {
                a = a.min(-decel);
            } else {
                veh.brake = None;
            }
        }
        let mut v_new = (v + a * DT).max(0.0);
        let mut ds = if v + a * DT >= 0.0 { (v + v_new) / 2.0 * DT } else { v * v / (2.0 * -a) };
        let limit = [hit.map(|h| h.gap - 0.3), stop].into_iter().flatten().fold(f64::INFINITY, f64::min);
        if ds > limit.max(0.0) {
            ds = limit.max(0.0);
            v_new = v_new.min(ds / DT);
        }
        veh.a = (v_new - v) / DT;
        veh.v = v_new;
        veh.s += ds;
        while veh.path.len() > 1 && veh.s > map.p(veh.path[0]).length {
            veh.s -= map.p(veh.path[0]).length;
            veh.path.remove(0);
        }
        // Release claims once the rear has left the connector.
        let rear_clear = !map.p(veh.path[0]).is_connector && veh.s - veh.length / 2.0 > 0.2;
        if rear_clear {
            let held: Vec<MapId> = veh.claims.iter().copied().filter(|c| !veh.path.contains(c)).collect();
            for c in held {
                veh.claims.retain(|x| *x != c);
                release(&mut self.claims, c, veh.id);
            }
        }
        // Lateral motion.
        let mut lat_rate = 0.0;
        if let Some(lc) = &mut veh.lc {
            // A car does not move sideways while standing (a vehicle that stopped mid-change for a walker slid
            // into it), and below LANE_CHANGE_FULL_SPEED the change runs slower, in step with the distance
            // driven: at full rate a truck crawling at 1.3 m/s slid sideways at its own speed, yawed 0.5 rad and
            // swung its front into a car standing in the lane beyond.
            let pace =
                if v_new > crate::motion::LATERAL_MIN_SPEED { (v_new / LANE_CHANGE_FULL_SPEED).min(1.0) } else { 0.0 };
            lc.elapsed += DT * pace;
            let x = lc.elapsed / lc.duration;
            veh.lat = lc.lat0 * (1.0 - smoothstep(x));
            lat_rate = -lc.lat0 * smoothstep_rate(x) / lc.duration * pace;
            if x >= 1.0 {
                veh.lc = None;
                veh.lat = 0.0;
            }
        }
        let mut pose = path_pose(map, &veh.path, veh.s, veh.lat);
        pose.heading = normalize_angle(pose.heading + (lat_rate / v_new.max(2.0)).atan());
        veh.pose = pose;
        // Leave the map at an exit.
        let last = map.p(*veh.path.last().expect("non-empty"));
        if last.next.is_empty() && remaining(map, &veh.path, veh.s) < -veh.length {
            for c in veh.claims.drain(..) {
                release(&mut self.claims, c, veh.id);
            }
            veh.path.clear();
            bodies[body_index].center = Point2::new(f64::INFINITY, f64::INFINITY);
        } else {
            bodies[body_index] = vehicle_body(&veh);
        }
        self.vehicles[i] = veh;
    }

    /// Whether no body stands within `r` metres of `p`.
    fn clear_around(&self, p: Point2, r: f64, bodies: &[Body]) -> bool {
        bodies.iter().all(|b| b.pedestrian || crate::motion::dist2(b.center, p) > (r + b.radius()).powi(2))
    }

    /// Fills the map with vehicles and cyclists at random places on lanes (before the warm-up).
    pub(crate) fn populate(&mut self) {
        let map = self.map;
        let lanes: Vec<(MapId, f64)> =
            map.pieces().iter().filter(|p| !p.is_connector && p.length > 40.0).map(|p| (p.id, p.length)).collect();
        let total: f64 = lanes.iter().map(|l| l.1).sum();
        if lanes.is_empty() {
            return;
        }
        let wanted = self.target_vehicles + self.target_cyclists;
        let mut tries = 0;
        while self.vehicles.len() < wanted && tries < wanted * 30 {
            tries += 1;
            let cyclist = self.vehicles.iter().filter(|v| v.kind == AgentKind::Bicycle).count() < self.target_cyclists;
            let mut x = self.rng.random::<f64>() * total;
            let mut lane = lanes[0];
            for l in &lanes {
                lane = *l;
                if x < l.1 {
                    break;
                }
                x -= l.1;
            }
            if cyclist && map.p(lane.0).right.is_some() {
                continue;
            }
            let s = self.rng.random_range(6.0..(lane.1 - 30.0));
            let p = map.p(lane.0).baseline.interpolate(s).position();
            let bodies = self.bodies();
            if !self.clear_around(p, 18.0, &bodies) {
                continue;
            }
            let mut veh = self.make_vehicle(lane.0, s, 0.0, cyclist);
            veh.v = 0.7 * self.vehicle_v0(&veh, lane.0);
            self.vehicles.push(veh);
        }
    }

    /// Spawns vehicles at map entries while fewer than wanted drive.
    pub(crate) fn spawn_vehicles(&mut self) {
        let map = self.map;
        if map.entries.is_empty() {
            return;
        }
        let cyclists = self.vehicles.iter().filter(|v| v.kind == AgentKind::Bicycle).count();
        let cars = self.vehicles.len() - cyclists;
        let cyclist = if cyclists < self.target_cyclists {
            true
        } else if cars < self.target_vehicles {
            false
        } else {
            return;
        };
        if self.rng.random::<f64>() > 0.3 {
            return;
        }
        let lane = map.entries[self.rng.random_range(0..map.entries.len())];
        if cyclist && map.p(lane).right.is_some() {
            return;
        }
        let s = 4.0;
        let p = map.p(lane).baseline.interpolate(s).position();
        let bodies = self.bodies();
        if !self.clear_around(p, 22.0, &bodies) {
            return;
        }
        if let Some(e) = &self.ego {
            if e.state.pose.position().distance(p) < 45.0 {
                return;
            }
        }
        let mut veh = self.make_vehicle(lane, s, 0.0, cyclist);
        veh.v = self.vehicle_v0(&veh, lane).min(8.0);
        self.vehicles.push(veh);
    }

    /// Pedestrians: a third cross at crosswalks, the others walk sidewalks.
    pub(crate) fn place_pedestrians(&mut self, count: usize) {
        let map = self.map;
        for k in 0..count {
            let crosser = !map.crosswalks.is_empty() && (k % 3 == 0 || map.sidewalks.is_empty());
            let speed = self.rng.random_range(1.1..1.6);
            let id = self.fresh_id();
            let mode = if crosser {
                let cw = self.rng.random_range(0..map.crosswalks.len());
                let wait = self.rng.random_range(0.0..10.0);
                PedMode::Crosser { cw, forward: self.rng.random::<bool>(), s: 0.0, crossing: false, wait }
            } else if !map.sidewalks.is_empty() {
                let path = self.rng.random_range(0..map.sidewalks.len());
                let len = map.sidewalks[path].length();
                let dir = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
                PedMode::Sidewalk { path, s: self.rng.random::<f64>() * len, dir }
            } else {
                continue;
            };
            let mut p = Pedestrian { id, mode, speed, pos: Point2::default(), heading: 0.0, vel: Point2::default() };
            let (pos, heading) = ped_pose(self, &p);
            p.pos = pos;
            p.heading = heading;
            self.peds.push(p);
        }
    }

    /// Parked cars at parking spots and small objects at shoulder spots.
    pub(crate) fn place_statics(&mut self, parked: usize, objects: usize) {
        let map = self.map;
        let mut spots: Vec<Pose2> = map.parking_spots.clone();
        for _ in 0..parked.min(spots.len()) {
            let k = self.rng.random_range(0..spots.len());
            let pose = spots.swap_remove(k);
            let id = self.fresh_id();
            let (length, width, height) =
                (self.rng.random_range(4.3..4.9), self.rng.random_range(1.8..1.95), self.rng.random_range(1.45..1.8));
            self.statics.push(StaticObject {
                id,
                staged: false,
                kind: AgentKind::Vehicle,
                pose,
                length,
                width,
                height,
            });
        }
        let mut spots: Vec<Pose2> = map.shoulder_spots.clone();
        for _ in 0..objects.min(spots.len()) {
            let k = self.rng.random_range(0..spots.len());
            let pose = spots.swap_remove(k);
            let id = self.fresh_id();
            let (kind, length, width, height) = match self.rng.random_range(0..4) {
                0 => (AgentKind::TrafficCone, 0.4, 0.4, 0.7),
                1 => (AgentKind::Barrier, 1.6, 0.4, 1.0),
                2 => (AgentKind::CzoneSign, 0.6, 0.3, 1.3),
                _ => (AgentKind::GenericObject, 0.8, 0.6, 0.9),
            };
            self.statics.push(StaticObject { id, staged: false, kind, pose, length, width, height });
        }
    }

    /// Whether a pedestrian may start crossing crosswalk `cw` now: no vehicle on it or about to reach it.
    fn crossing_safe(&self, cw: usize) -> bool {
        let map = self.map;
        for veh in &self.vehicles {
            let mut off = 0.0;
            for id in veh.path.iter().take(4) {
                let p = map.p(*id);
                for (k, s_in, s_out) in &p.crosswalks {
                    if *k != cw {
                        continue;
                    }
                    let front = veh.s + veh.length / 2.0;
                    let rear = veh.s - veh.length / 2.0;
                    let d = off + s_in - front;
                    if d < 0.0 && off + s_out > rear - 1.0 {
                        return false;
                    }
                    if d >= 0.0 && veh.v > 0.5 && d < (6.0 * veh.v).max(12.0) {
                        return false;
                    }
                }
                off += p.length;
                if off > 120.0 {
                    break;
                }
            }
        }
        if let Some(e) = &self.ego {
            let poly = &map.crosswalks[cw].polygon;
            let fp = PACIFICA.footprint(e.state.pose);
            if fp.polygon().intersects(poly) {
                return false;
            }
            let (lo, hi) = poly.bounds();
            let center = (lo + hi) * 0.5;
            let radius = lo.distance(hi) / 2.0;
            let front = e.state.pose.advance(PACIFICA.front_length).position();
            let d = front.distance(center) - radius;
            let toward = (center - front).dot(e.state.pose.direction()) > -radius;
            if e.state.speed > 0.5 && toward && d < (6.0 * e.state.speed).max(15.0) {
                return false;
            }
        }
        true
    }

    pub(crate) fn step_pedestrians(&mut self, bodies: &[Body]) {
        let mut gone: Vec<u32> = Vec::new();
        for i in 0..self.peds.len() {
            let mut p = self.peds[i].clone();
            // A walker on a crosswalk waits while a vehicle stands right in its way.
            let mut blocked = false;
            let walking = match p.mode {
                PedMode::Crosser { crossing, .. } => crossing,
                PedMode::StepOut { s, .. } => s > 0.0,
                PedMode::Sidewalk { .. } => false,
            };
            if walking {
                let mut q = p.clone();
                match &mut q.mode {
                    PedMode::Crosser { s, .. } | PedMode::StepOut { s, .. } => *s += q.speed * 0.5,
                    PedMode::Sidewalk { .. } => {}
                }
                let ahead = ped_pose(self, &q).0;
                blocked = bodies.iter().any(|b| {
                    (b.id == EGO_ID || b.lane.is_some())
                        && b.center.distance(ahead) < b.radius() + 1.0
                        && b.oriented_box().inflated(0.5).contains(ahead)
                });
            }
            match &mut p.mode {
                PedMode::Sidewalk { path, s, dir } => {
                    let len = self.map.sidewalks[*path].length();
                    *s += *dir * p.speed * DT;
                    if *s > len || *s < 0.0 {
                        *dir = -*dir;
                        *s = s.clamp(0.0, len);
                    }
                }
                PedMode::Crosser { cw, forward, s, crossing, wait } => {
                    let len = self.map.crosswalks[*cw].path.length();
                    if *crossing {
                        if !blocked {
                            *s += p.speed * DT;
                        }
                        if *s >= len {
                            *crossing = false;
                            *forward = !*forward;
                            *s = 0.0;
                            *wait = self.rng.random_range(2.0..12.0);
                        }
                    } else {
                        *wait -= DT;
                        let id = self.map.crosswalks[*cw].id;
                        let cross_time = len / p.speed;
                        if *wait <= 0.0
                            && self.map.walk_allowed(id, self.t)
                            && self.map.walk_allowed(id, self.t + 0.6 * cross_time)
                            && self.crossing_safe(*cw)
                        {
                            *crossing = true;
                        }
                    }
                }
                PedMode::StepOut { from, dir, len, s } => {
                    if *s == 0.0 && !self.step_out_go(*from, *dir, bodies) {
                        // Waiting at the curb.
                    } else if !blocked {
                        *s = (*s + p.speed * DT).min(*len);
                    }
                    if *s >= *len {
                        gone.push(p.id);
                    }
                }
            }
            let (pos, heading) = ped_pose(self, &p);
            p.vel = (pos - p.pos) * (1.0 / DT);
            if p.vel.norm() > 3.0 {
                p.vel = Point2::default();
            }
            p.pos = pos;
            p.heading = heading;
            self.peds[i] = p;
        }
        // Staged pedestrians who have crossed leave the world.
        self.peds.retain(|p| !gone.contains(&p.id));
    }
}

fn release(claims: &mut std::collections::BTreeMap<MapId, Vec<u32>>, c: MapId, id: u32) {
    if let Some(v) = claims.get_mut(&c) {
        v.retain(|x| *x != id);
        if v.is_empty() {
            claims.remove(&c);
        }
    }
}

/// A pedestrian's position and heading from its mode.
fn ped_pose(sim: &Sim<'_>, p: &Pedestrian) -> (Point2, f64) {
    match p.mode {
        PedMode::Sidewalk { path, s, dir } => {
            let pose = sim.map.sidewalks[path].interpolate(s);
            let h = if dir > 0.0 { pose.heading } else { normalize_angle(pose.heading + std::f64::consts::PI) };
            (pose.position(), h)
        }
        PedMode::StepOut { from, dir, s, .. } => (from + dir * s, dir.angle()),
        PedMode::Crosser { cw, forward, s, .. } => {
            let path = &sim.map.crosswalks[cw].path;
            let len = path.length();
            let (st, flip) = if forward { (s, false) } else { (len - s, true) };
            let pose = path.interpolate(st);
            let h = if flip { normalize_angle(pose.heading + std::f64::consts::PI) } else { pose.heading };
            (pose.position(), h)
        }
    }
}
