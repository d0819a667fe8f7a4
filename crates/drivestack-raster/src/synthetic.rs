//! A dense synthetic scene built by hand: the workload RAP's renderer was timed on (PEERS.md §3b: 120 lanes,
//! 30 road boundaries, 8 crosswalks, 40 boxes, 8 lights), for `drivestack bench render` and for pictures.
//!
//! Five parallel four-lane roads (two lanes each way) run along x from −40 m to 200 m, 30 m apart, each cut
//! into six 40 m stretches (5 × 4 × 6 = 120 lanes); every road has a median, lane dividers and two road edges
//! cut into three pieces (30 road-edge lines). Eight crosswalks cross the roads, eight lane connectors carry
//! lights (alternately red and green), and 40 agents (34 vehicles, 4 pedestrians, 2 bicycles) stand around the
//! ego, which drives east on the middle road.

use drivestack_scene::geom::Polyline;
use drivestack_scene::map::{Area, Boundary, BoundaryKind, Lane, LaneConnector, Roadblock, TurnType};
use drivestack_scene::{
    navsim_rig, Agent, AgentKind, DrivingCommand, EgoStatus, Frame, LightState, Map, MapLayers, Point2, Polygon, Pose2,
    Scene, TrafficLightStatus,
};

const LANE_W: f64 = 3.5;
const ROADS: [f64; 5] = [-60.0, -30.0, 0.0, 30.0, 60.0];
const X0: f64 = -40.0;
const STRETCH: f64 = 40.0;
const STRETCHES: usize = 6;

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
    Polygon::rectangle(Point2::new(x0.min(x1), y0.min(y1)), Point2::new(x0.max(x1), y0.max(y1)))
}

/// The dense scene and its map. The ego's rear axle is at (0, −1.75) heading +x (in the right-hand lane of the
/// middle road's eastbound half), so ego frame and global frame differ by a translation only.
pub fn dense_scene() -> (Scene, Map) {
    let mut l = MapLayers { name: "dense-bench".into(), ..MapLayers::default() };
    let mut id = 1000u64;
    let mut next = || {
        id += 1;
        id
    };
    for &yc in &ROADS {
        // Eastbound lanes below the centre line (y < yc), westbound above.
        for k in 0..STRETCHES {
            let (x0, x1) = (X0 + k as f64 * STRETCH, X0 + (k + 1) as f64 * STRETCH);
            for (sign, forward) in [(-1.0, true), (1.0, false)] {
                let rb = next();
                let mut lane_ids = Vec::new();
                for i in 0..2 {
                    let (ya, yb) = (yc + sign * LANE_W * i as f64, yc + sign * LANE_W * (i + 1) as f64);
                    let ym = (ya + yb) / 2.0;
                    let pts = if forward {
                        vec![Point2::new(x0, ym), Point2::new(x1, ym)]
                    } else {
                        vec![Point2::new(x1, ym), Point2::new(x0, ym)]
                    };
                    let lid = next();
                    lane_ids.push(lid);
                    l.lanes.push(Lane {
                        id: lid,
                        roadblock_id: rb,
                        index: i,
                        polygon: rect(x0, ya, x1, yb),
                        baseline: Polyline::new(pts),
                        speed_limit_mps: Some(13.9),
                        left_boundary_id: 0,
                        right_boundary_id: 0,
                        left_neighbor: None,
                        right_neighbor: None,
                        outgoing_connectors: vec![],
                        incoming_connectors: vec![],
                    });
                }
                l.roadblocks.push(Roadblock {
                    id: rb,
                    polygon: rect(x0, yc, x1, yc + sign * 2.0 * LANE_W),
                    lane_ids,
                    incoming: vec![],
                    outgoing: vec![],
                });
            }
        }
        let (xa, xb) = (X0, X0 + STRETCHES as f64 * STRETCH);
        let line = |y: f64, a: f64, b: f64| Polyline::new(vec![Point2::new(a, y), Point2::new(b, y)]);
        l.boundaries.push(Boundary { id: next(), kind: BoundaryKind::Median, line: line(yc, xa, xb) });
        for y in [yc - LANE_W, yc + LANE_W] {
            l.boundaries.push(Boundary { id: next(), kind: BoundaryKind::LaneDivider, line: line(y, xa, xb) });
        }
        for y in [yc - 2.0 * LANE_W, yc + 2.0 * LANE_W] {
            for piece in 0..3 {
                let a = xa + piece as f64 * 80.0;
                l.boundaries.push(Boundary { id: next(), kind: BoundaryKind::RoadEdge, line: line(y, a, a + 80.0) });
            }
        }
        let walk_lo = rect(xa, yc - 2.0 * LANE_W - 3.0, xb, yc - 2.0 * LANE_W);
        let walk_hi = rect(xa, yc + 2.0 * LANE_W, xb, yc + 2.0 * LANE_W + 3.0);
        l.walkways.push(Area { id: next(), polygon: walk_lo });
        l.walkways.push(Area { id: next(), polygon: walk_hi });
    }
    // Crosswalks at x = 30 m and 110 m across the middle roads.
    for &x in &[30.0, 110.0] {
        for &yc in &ROADS[1..] {
            l.crosswalks.push(Area { id: next(), polygon: rect(x, yc - 2.0 * LANE_W, x + 4.0, yc + 2.0 * LANE_W) });
        }
    }
    // Lights on eight connectors between stretches of the eastbound middle-road lanes and its neighbours.
    let mut lights = Vec::new();
    for (k, &(yc, x)) in [(0.0, 40.0), (0.0, 80.0), (30.0, 40.0), (-30.0, 40.0)].iter().enumerate() {
        for i in 0..2 {
            let ym = yc - LANE_W * (i as f64 + 0.5);
            let cid = next();
            l.lane_connectors.push(LaneConnector {
                id: cid,
                roadblock_connector_id: 0,
                from_lane: 0,
                to_lane: 0,
                turn: TurnType::Straight,
                polygon: rect(x - 10.0, ym - LANE_W / 2.0, x + 10.0, ym + LANE_W / 2.0),
                baseline: Polyline::new(vec![Point2::new(x - 10.0, ym), Point2::new(x + 10.0, ym)]),
                speed_limit_mps: None,
                intersection_id: None,
                stop_line_ids: vec![],
            });
            let state = if (k + i) % 2 == 0 { LightState::Red } else { LightState::Green };
            lights.push(TrafficLightStatus { lane_connector_id: cid, state });
        }
    }
    lights.sort_by_key(|l| l.lane_connector_id);
    // 40 agents: vehicles in lanes ahead and around, a few pedestrians on crosswalks, two bicycles.
    let mut agents = Vec::new();
    let mut push = |kind: AgentKind, x: f64, y: f64, h: f64, (len, wid, hgt): (f64, f64, f64)| {
        let n = agents.len();
        agents.push(Agent {
            track_token: format!("agent{n:03}"),
            kind,
            pose: Pose2::new(x, y, h),
            length: len,
            width: wid,
            height: hgt,
            velocity: Point2::new(0.0, 0.0),
        });
    };
    let car = (4.6, 1.9, 1.6);
    for i in 0..34 {
        let road = ROADS[[2, 2, 2, 1, 3, 2, 1, 3][i % 8]];
        let lane = (i % 4) as f64;
        let y = road - LANE_W * 1.5 + LANE_W * lane;
        let heading = if lane < 2.0 { 0.0 } else { std::f64::consts::PI };
        let x = 8.0 + (i as f64 * 37.0) % 150.0;
        let size = if i % 9 == 4 { (11.0, 2.6, 3.4) } else { car };
        push(AgentKind::Vehicle, x, y, heading, size);
    }
    for (i, &(x, y)) in [(31.0, -3.0), (32.5, 2.5), (112.0, 27.0), (111.0, -1.0)].iter().enumerate() {
        push(
            AgentKind::Pedestrian,
            x,
            y,
            std::f64::consts::FRAC_PI_2 * if i % 2 == 0 { 1.0 } else { -1.0 },
            (0.6, 0.6, 1.75),
        );
    }
    push(AgentKind::Bicycle, 22.0, -7.5, 0.0, (1.8, 0.6, 1.7));
    push(AgentKind::Bicycle, 60.0, 6.5, std::f64::consts::PI, (1.8, 0.6, 1.7));
    let ego = EgoStatus {
        pose: Pose2::new(0.0, -1.75, 0.0),
        velocity: Point2::new(8.0, 0.0),
        acceleration: Point2::new(0.0, 0.0),
        driving_command: DrivingCommand::Straight,
    };
    let frames: Vec<Frame> = (0..4)
        .map(|k| Frame {
            token: format!("{:016x}", 0xde45_e000u64 + k as u64),
            timestamp_us: k as i64 * 500_000,
            ego: EgoStatus { pose: Pose2::new(-4.0 * (3 - k) as f64, -1.75, 0.0), ..ego },
            agents: agents.clone(),
            traffic_lights: lights.clone(),
            roadblock_ids: vec![],
            images: Default::default(),
            teacher_images: Default::default(),
        })
        .collect();
    let scene = Scene {
        token: frames[3].token.clone(),
        log_name: "dense-bench".into(),
        map_name: l.name.clone(),
        num_history_frames: 4,
        num_future_frames: 0,
        frames,
        cameras: navsim_rig(),
        situations: vec![],
    };
    (scene, Map::new(l))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dense_scene_has_raps_workload() {
        let (scene, map) = dense_scene();
        let l = &map.layers;
        assert!(l.lanes.len() >= 120, "{}", l.lanes.len());
        assert_eq!(l.boundaries.iter().filter(|b| b.kind == BoundaryKind::RoadEdge).count(), 30);
        assert_eq!(l.crosswalks.len(), 8);
        let f = scene.current_frame();
        assert_eq!(f.agents.len(), 40);
        assert_eq!(f.traffic_lights.len(), 8);
        assert!(f.traffic_lights.iter().any(|t| t.state == LightState::Red));
        assert!(f.traffic_lights.iter().any(|t| t.state == LightState::Green));
    }
}
