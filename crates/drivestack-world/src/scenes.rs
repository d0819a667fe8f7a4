//! 2 Hz frames and NAVSIM-style scenes: tokens, agents near the ego, lights, route roadblocks, the driving
//! command (OpenScene's rule on the route centreline) and situation tags.

use crate::generate::mix;
use crate::motion::EGO_ID;
use crate::sim::Sim;
use crate::simmap::{coarse_to_fine, project, SimMap};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::map::{DrivableKind, TurnType};
use drivestack_scene::scene::NUM_HISTORY_FRAMES;
use drivestack_scene::{
    navsim_rig, Agent, AgentKind, DrivingCommand, EgoStatus, Frame, LightState, MapId, Point2, Polyline, Pose2, Scene,
    Situation, TrafficLightStatus, PACIFICA,
};
use std::collections::BTreeSet;

/// Microseconds of the first frame of log 0; logs are an hour apart.
const BASE_TIMESTAMP_US: i64 = 1_700_000_000_000_000;
const SALT_FRAME: u64 = 0x4652_4D00;
const SALT_TRACK: u64 = 0x5452_4B00;
/// Distance ahead on the route centreline that decides the driving command (OpenScene).
const COMMAND_LOOKAHEAD: f64 = 20.0;
/// Lateral offset of that point beyond which the command is left / right.
const COMMAND_LATERAL: f64 = 2.0;

/// A 16-hex-character token from a seed and two numbers.
pub(crate) fn token(seed: u64, a: u64, b: u64) -> String {
    format!("{:016x}", mix(seed, a, b))
}

/// What a frame says about the situation (computed from the simulation when the frame is recorded).
#[derive(Debug, Clone, Default)]
pub(crate) struct FrameInfo {
    pub following: bool,
    pub in_intersection: bool,
    pub red_ahead: bool,
    pub pedestrian_crossing: bool,
    /// Lane (and its roadblock) under the ego's rear axle.
    pub lane: Option<(MapId, MapId)>,
    pub stopped: bool,
    /// A standing object or car in the ego's lane within 60 m ahead.
    pub blocked: bool,
    /// A cyclist in the ego's lane within 50 m ahead.
    pub cyclist_ahead: bool,
    /// The vehicle ahead in the ego's lane decelerates at 3.5 m/s² or more.
    pub lead_braking: bool,
    /// A vehicle changes from the next lane into the ego's, ahead of it within 35 m.
    pub cut_in: bool,
    /// A pedestrian walks across the road away from crosswalks within 50 m of the ego.
    pub step_out: bool,
    /// The ego's next connector (within 40 m, or under it) is a left turn that oncoming straight or right
    /// movements may cross now (a permissive left).
    pub left_oncoming: bool,
    /// The ego's next connector shows yellow within [`yellow_decision_range`].
    pub yellow_ahead: bool,
    pub speed: f64,
    pub heading: f64,
    pub position: Point2,
}

/// The route centreline: baselines of the route's lanes and connectors from the ego's lane on, with the start
/// stations of its connectors.
pub(crate) fn route_centerline(map: &SimMap, route: &[MapId], p: Point2) -> Option<(Polyline, Vec<(MapId, f64)>)> {
    let first = *route.first()?;
    let candidates: Vec<MapId> = if let Some(rb) = map.map.roadblock(first) {
        rb.lane_ids.clone()
    } else {
        map.map.roadblock_connector(first)?.lane_connector_ids.clone()
    };
    let cur = candidates
        .iter()
        .copied()
        .min_by(|a, b| project(map.p(*a), p).lateral.abs().total_cmp(&project(map.p(*b), p).lateral.abs()))?;
    let mut pieces = vec![cur];
    for b in &route[1..] {
        let last = *pieces.last().expect("non-empty");
        let lp = map.p(last);
        if lp.is_connector {
            match lp.next.first() {
                Some(n) if map.p(*n).block == *b => pieces.push(*n),
                _ => break,
            }
        } else if let Some(rbc) = map.map.roadblock_connector(*b) {
            let own = rbc.lane_connector_ids.iter().copied().find(|c| map.p(*c).prev.contains(&last));
            let lane_index = map.map.lane(last).map_or(0, |l| l.index as i64);
            let any = rbc.lane_connector_ids.iter().copied().min_by_key(|c| {
                map.p(*c)
                    .prev
                    .first()
                    .and_then(|l| map.map.lane(*l))
                    .map_or(i64::MAX, |l| (l.index as i64 - lane_index).abs())
            });
            match own.or(any) {
                Some(c) => pieces.push(c),
                None => break,
            }
        } else {
            break;
        }
    }
    let mut line = map.p(pieces[0]).baseline.clone();
    let mut starts = Vec::new();
    for id in &pieces[1..] {
        let p = map.p(*id);
        if p.is_connector {
            starts
                .push((*id, line.length() + p.baseline.first().map_or(0.0, |q| q.distance(line.last().unwrap_or(q)))));
        }
        line = line.concat(&p.baseline);
    }
    Some((line, starts))
}

/// NAVSIM's driving command: the route centreline's point 20 m ahead of the ego's projection, in the ego frame.
pub(crate) fn driving_command(line: Option<&Polyline>, pose: Pose2) -> DrivingCommand {
    let Some(line) = line else { return DrivingCommand::Unknown };
    if line.len() < 2 {
        return DrivingCommand::Unknown;
    }
    let s = line.project(pose.position()).station;
    if s + COMMAND_LOOKAHEAD > line.length() {
        return DrivingCommand::Unknown;
    }
    let local = pose.inverse_transform_point(line.interpolate(s + COMMAND_LOOKAHEAD).position());
    if local.y > COMMAND_LATERAL {
        DrivingCommand::Left
    } else if local.y < -COMMAND_LATERAL {
        DrivingCommand::Right
    } else {
        DrivingCommand::Straight
    }
}

/// Records the current state as frame `index` of a log.
pub(crate) fn record_frame(sim: &Sim<'_>, seed: u64, log: usize, index: usize, radius: f64) -> (Frame, FrameInfo) {
    let map = sim.map;
    let ego = sim.ego.as_ref().expect("frames are recorded once the ego is placed");
    let pose = ego.state.pose;
    let v = ego.state.speed;
    let route: Vec<MapId> = ego.route[ego.idx.min(ego.route.len())..].to_vec();
    let centre = route_centerline(map, &route, pose.position());
    let command = driving_command(centre.as_ref().map(|c| &c.0), pose);
    let ego_status = EgoStatus {
        pose,
        velocity: Point2::new(v, 0.0),
        acceleration: Point2::new(ego.state.acceleration, v * ego.yaw_rate),
        driving_command: command,
    };
    let here = pose.position();
    let bodies = sim.bodies();
    let mut agents: Vec<Agent> = bodies
        .iter()
        .filter(|b| b.id != EGO_ID && b.center.distance(here) <= radius)
        .map(|b| Agent {
            track_token: token(seed, SALT_TRACK ^ log as u64, b.id as u64),
            kind: b.kind,
            pose: Pose2::new(b.center.x, b.center.y, b.heading),
            length: b.length,
            width: b.width,
            height: b.height,
            velocity: b.velocity,
        })
        .collect();
    agents.sort_by(|a, b| a.track_token.cmp(&b.track_token));
    let traffic_lights: Vec<TrafficLightStatus> = map
        .signalized()
        .iter()
        .filter_map(|c| map.light(*c, sim.t).map(|state| TrafficLightStatus { lane_connector_id: *c, state }))
        .collect();

    // Situations.
    let mut info = FrameInfo {
        stopped: v < crate::filter::STATIONARY_MPS,
        speed: v,
        heading: pose.heading,
        position: pose.position(),
        ..FrameInfo::default()
    };
    let center = PACIFICA.footprint(pose).center.position();
    info.in_intersection = map.map.intersection_at(center).is_some();
    if let Some((line, starts)) = &centre {
        let s0 = coarse_to_fine(line, here).station;
        let front = s0 + PACIFICA.front_length;
        info.following = agents.iter().any(|a| {
            if a.kind != AgentKind::Vehicle {
                return false;
            }
            let q = coarse_to_fine(line, a.pose.position());
            let ahead = q.station - front;
            ahead > -1.0
                && ahead < 40.0 + a.length / 2.0
                && q.lateral.abs() < 1.75
                && normalize_angle(a.pose.heading - q.heading).abs() < 0.8
        });
        if let Some((c, st)) = starts.iter().find(|(_, st)| *st - front > -0.5) {
            info.red_ahead = *st - front < 40.0 && map.light(*c, sim.t) == Some(LightState::Red);
            info.yellow_ahead =
                *st - front < yellow_decision_range(v) && map.light(*c, sim.t) == Some(LightState::Yellow);
        }
        // Bodies in the ego's lane ahead: (distance ahead of the front bumper, body).
        let in_lane: Vec<(f64, &crate::motion::Body)> = bodies
            .iter()
            .filter(|b| b.id != EGO_ID && b.center.distance(here) < 80.0)
            .filter_map(|b| {
                let q = coarse_to_fine(line, b.center);
                let ahead = q.station - front - b.length / 2.0;
                (q.lateral.abs() < 1.75 && ahead > -1.0 && ahead < 60.0).then_some((ahead, b))
            })
            .collect();
        info.blocked = in_lane.iter().any(|(_, b)| b.lane.is_none() && !b.pedestrian && b.velocity.norm() < 0.3);
        info.cyclist_ahead = in_lane.iter().any(|(d, b)| b.kind == AgentKind::Bicycle && *d < 50.0);
        let leader = in_lane
            .iter()
            .filter(|(d, b)| b.kind == AgentKind::Vehicle && b.lane.is_some() && *d < 40.0)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        info.lead_braking = leader.is_some_and(|(_, b)| sim.vehicles.iter().any(|veh| veh.id == b.id && veh.a <= -3.5));
        // The next connector: a permissive left with oncoming traffic?
        if let Some((c, st)) = starts.iter().find(|(c, st)| *st + map.p(*c).length - front > 0.0) {
            let piece = map.p(*c);
            if piece.turn == Some(TurnType::Left) && *st - front < 40.0 && map.light(*c, sim.t) != Some(LightState::Red)
            {
                let crossing: Vec<MapId> = map
                    .ego_conflicts(*c)
                    .filter(|x| matches!(map.p(*x).turn, Some(TurnType::Straight) | Some(TurnType::Right)))
                    .collect();
                // Permissive: a crossing straight or right movement of the oncoming approach has no red now.
                info.left_oncoming = crossing.iter().any(|x| map.light(*x, sim.t) != Some(LightState::Red));
            }
        }
    }
    info.step_out = sim
        .peds
        .iter()
        .any(|p| matches!(p.mode, crate::sim::PedMode::StepOut { s, .. } if s > 0.0) && p.pos.distance(here) < 50.0);
    info.pedestrian_crossing = agents.iter().any(|a| {
        a.kind == AgentKind::Pedestrian
            && a.pose.position().distance(here) < 40.0
            && map.crosswalks.iter().any(|cw| cw.polygon.contains(a.pose.position()))
    });
    info.lane = map
        .map
        .drivable_index()
        .containing(here)
        .find(|o| o.key.0 == DrivableKind::Roadblock)
        .and_then(|o| map.map.roadblock(o.key.1))
        .and_then(|rb| {
            rb.lane_ids
                .iter()
                .copied()
                .min_by(|a, b| {
                    project(map.p(*a), here).lateral.abs().total_cmp(&project(map.p(*b), here).lateral.abs())
                })
                .map(|l| (l, rb.id))
        });
    if let Some((lane, _)) = info.lane {
        let fwd = pose.direction();
        info.cut_in = sim.vehicles.iter().any(|veh| {
            let ahead = (veh.pose.position() - here).dot(fwd) - PACIFICA.front_length - veh.length / 2.0;
            veh.path.first() == Some(&lane)
                && veh.lc.is_some_and(|lc| lc.lat0.abs() > 2.0)
                && (-2.0..35.0).contains(&ahead)
        });
    }
    let frame = Frame {
        token: token(seed, SALT_FRAME ^ log as u64, index as u64),
        timestamp_us: BASE_TIMESTAMP_US + log as i64 * 3_600_000_000 + index as i64 * 500_000,
        ego: ego_status,
        agents,
        traffic_lights,
        roadblock_ids: route,
        images: Default::default(),
        teacher_images: Default::default(),
    };
    (frame, info)
}

/// How far before a yellow light the ego still has a stop-or-go decision to make (m): 50 m, or the distance it
/// covers in 4.5 s at speed `v` when that is longer (at the arterial's 15.6 m/s, 70 m: from there it can no
/// longer reach the line within a 4 s yellow and must brake, at about 1.7 m/s²).
fn yellow_decision_range(v: f64) -> f64 {
    (v * 4.5).max(50.0)
}

/// The situations of the scene whose current frame is `cur` and whose last future frame is `cur + future`.
fn situations(infos: &[FrameInfo], cur: usize, future: usize) -> Vec<Situation> {
    let lo = cur + 1 - NUM_HISTORY_FRAMES;
    let hi = cur + future;
    let now = &infos[cur];
    let mut out = BTreeSet::new();
    if now.following {
        out.insert(Situation::Following);
    }
    if infos[cur..=hi].iter().any(|i| i.in_intersection) {
        out.insert(Situation::Intersection);
    }
    if now.red_ahead {
        out.insert(Situation::RedLight);
    }
    if now.pedestrian_crossing {
        out.insert(Situation::PedestrianCrossing);
    }
    let lane_change = (lo..hi).any(|k| match (infos[k].lane, infos[k + 1].lane) {
        (Some((a, ra)), Some((b, rb))) => ra == rb && a != b,
        _ => false,
    });
    if lane_change {
        out.insert(Situation::LaneChange);
    }
    if now.stopped {
        out.insert(Situation::Stopped);
    }
    let around = |before: usize, after: usize| &infos[cur.saturating_sub(before)..=(cur + after).min(hi)];
    if now.blocked {
        out.insert(Situation::BlockedLane);
    }
    if now.cyclist_ahead {
        out.insert(Situation::CyclistAhead);
    }
    if around(2, 2).iter().any(|i| i.lead_braking) {
        out.insert(Situation::LeadBraking);
    }
    if around(2, 3).iter().any(|i| i.cut_in) {
        out.insert(Situation::CutIn);
    }
    if around(1, 3).iter().any(|i| i.step_out) {
        out.insert(Situation::PedestrianStepOut);
    }
    if around(0, 4).iter().any(|i| i.left_oncoming) {
        out.insert(Situation::UnprotectedLeft);
    }
    if now.yellow_ahead {
        out.insert(Situation::YellowLight);
    }
    // A curve at speed: straight ahead at the current speed would leave the lane (the 4 s pose lies 1.5 m or
    // more to the side) on a curve of the road itself, not in an intersection or a lane change.
    let end = (cur + drivestack_scene::trajectory::TRAJECTORY_POSES).min(hi);
    let turn = normalize_angle(infos[end].heading - now.heading).abs();
    let origin = Pose2::new(now.position.x, now.position.y, now.heading);
    let side = origin.inverse_transform_point(infos[end].position).y.abs();
    if now.speed >= 7.0
        && side >= 1.5
        && turn >= 0.1
        && !out.contains(&Situation::LaneChange)
        && !infos[cur..=end].iter().any(|i| i.in_intersection)
    {
        out.insert(Situation::CurveAtSpeed);
    }
    out.into_iter().collect()
}

/// Sliding windows of 4 history and `future` future frames (NAVSIM's navtest: 10), every `stride` frames.
pub(crate) fn cut_scenes(
    frames: &[Frame],
    infos: &[FrameInfo],
    log_name: &str,
    map_name: &str,
    stride: usize,
    future: usize,
) -> Vec<Scene> {
    let need = NUM_HISTORY_FRAMES + future;
    if frames.len() < need {
        return Vec::new();
    }
    let cameras = navsim_rig();
    let mut out = Vec::new();
    let mut cur = NUM_HISTORY_FRAMES - 1;
    while cur + future < frames.len() {
        let window = frames[cur + 1 - NUM_HISTORY_FRAMES..=cur + future].to_vec();
        out.push(Scene {
            token: frames[cur].token.clone(),
            log_name: log_name.to_string(),
            map_name: map_name.to_string(),
            num_history_frames: NUM_HISTORY_FRAMES,
            num_future_frames: future,
            frames: window,
            cameras: cameras.clone(),
            situations: situations(infos, cur, future),
        });
        cur += stride.max(1);
    }
    out
}
