//! A small hand-built world for the tests: a two-lane one-way road with an opposing two-lane road beyond a
//! median, a signalized intersection box, a crosswalk, a walkway, agents and lights.
//!
//! The map is built in a "road frame" (road along +x, ego lane centre at y = −1.75) and placed in the global
//! frame by `WORLD`, so that rendering has to undo a real rotation; the ego's current rear axle sits at road
//! (0, −1.75) heading along the road, hence ego-local = road − (0, −1.75).

#![allow(dead_code)]

use drivestack_scene::geom::Polyline;
use drivestack_scene::map::{
    Area, Boundary, BoundaryKind, Intersection, Lane, LaneConnector, Roadblock, StopLine, StopLineKind, TurnType,
};
use drivestack_scene::{
    Agent, AgentKind, DrivingCommand, EgoStatus, Frame, LightState, Map, MapLayers, Point2, Polygon, Pose2, Scene,
    Situation, TrafficLightStatus,
};

/// Road frame → global frame.
pub const WORLD: Pose2 = Pose2::new(350.0, -120.0, 0.7);
/// The ego's current rear axle, road frame.
pub const EGO_ROAD: Point2 = Point2::new(0.0, -1.75);

pub fn g(x: f64, y: f64) -> Point2 {
    WORLD.transform_point(Point2::new(x, y))
}

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
    Polygon::new(vec![g(x0, y0), g(x1, y0), g(x1, y1), g(x0, y1)])
}

fn line(pts: &[(f64, f64)]) -> Polyline {
    Polyline::new(pts.iter().map(|&(x, y)| g(x, y)).collect())
}

/// Ego-local point → road frame.
pub fn road_of_local(p: Point2) -> Point2 {
    p + EGO_ROAD
}

/// A lane of the straight road (road x −60 … 20) between `y0` and `y1`.
fn lane(id: u64, rb: u64, index: u32, (y0, y1): (f64, f64), forward: bool) -> Lane {
    let (x0, x1) = (-60.0, 20.0);
    let yc = (y0 + y1) / 2.0;
    let baseline = if forward { line(&[(x0, yc), (x1, yc)]) } else { line(&[(x1, yc), (x0, yc)]) };
    Lane {
        id,
        roadblock_id: rb,
        index,
        polygon: rect(x0, y0, x1, y1),
        baseline,
        speed_limit_mps: Some(13.9),
        left_boundary_id: 0,
        right_boundary_id: 0,
        left_neighbor: None,
        right_neighbor: None,
        outgoing_connectors: vec![],
        incoming_connectors: vec![],
    }
}

fn connector(id: u64, from: u64, to: u64, turn: TurnType, pts: &[(f64, f64)]) -> LaneConnector {
    LaneConnector {
        id,
        roadblock_connector_id: 0,
        from_lane: from,
        to_lane: to,
        turn,
        polygon: rect(20.0, pts[0].1 - 1.75, 40.0, pts[0].1 + 1.75),
        baseline: line(pts),
        speed_limit_mps: None,
        intersection_id: Some(30),
        stop_line_ids: vec![40],
    }
}

pub fn map() -> Map {
    let layers = MapLayers {
        name: "test-town".into(),
        roadblocks: vec![
            Roadblock {
                id: 1,
                polygon: rect(-60.0, -3.5, 20.0, 3.5),
                lane_ids: vec![10, 11],
                incoming: vec![],
                outgoing: vec![],
            },
            Roadblock {
                id: 2,
                polygon: rect(-60.0, 3.5, 20.0, 10.5),
                lane_ids: vec![12, 13],
                incoming: vec![],
                outgoing: vec![],
            },
            Roadblock {
                id: 3,
                polygon: rect(40.0, -3.5, 120.0, 10.5),
                lane_ids: vec![],
                incoming: vec![],
                outgoing: vec![],
            },
        ],
        roadblock_connectors: vec![],
        lanes: vec![
            lane(10, 1, 0, (0.0, 3.5), true),
            lane(11, 1, 1, (-3.5, 0.0), true),
            lane(12, 2, 0, (7.0, 10.5), false),
            lane(13, 2, 1, (3.5, 7.0), false),
        ],
        lane_connectors: vec![
            connector(100, 11, 0, TurnType::Straight, &[(20.0, -1.75), (40.0, -1.75)]),
            connector(101, 10, 0, TurnType::Straight, &[(20.0, 1.75), (40.0, 1.75)]),
            connector(102, 10, 0, TurnType::Left, &[(20.0, 1.75), (28.0, 3.0), (33.0, 9.0), (34.0, 18.0)]),
        ],
        intersections: vec![Intersection { id: 30, polygon: rect(20.0, -10.0, 40.0, 20.0), signalized: true }],
        stop_lines: vec![StopLine {
            id: 40,
            polygon: rect(19.4, -3.5, 19.9, 3.5),
            kind: StopLineKind::TrafficLight,
            lane_connector_ids: vec![100, 101, 102],
        }],
        crosswalks: vec![Area { id: 50, polygon: rect(15.0, -3.5, 18.5, 10.5) }],
        walkways: vec![
            Area { id: 51, polygon: rect(-60.0, 10.5, 15.0, 14.0) },
            Area { id: 52, polygon: rect(-60.0, -7.0, 15.0, -3.5) },
        ],
        carpark_areas: vec![Area { id: 53, polygon: rect(-40.0, -25.0, -10.0, -7.0) }],
        generic_drivable_areas: vec![],
        road_segments: vec![],
        boundaries: vec![
            Boundary { id: 60, kind: BoundaryKind::LaneDivider, line: line(&[(-60.0, 0.0), (20.0, 0.0)]) },
            Boundary { id: 61, kind: BoundaryKind::Median, line: line(&[(-60.0, 3.5), (20.0, 3.5)]) },
            Boundary { id: 62, kind: BoundaryKind::LaneDivider, line: line(&[(-60.0, 7.0), (20.0, 7.0)]) },
            Boundary { id: 63, kind: BoundaryKind::RoadEdge, line: line(&[(-60.0, -3.5), (15.0, -3.5)]) },
            Boundary { id: 64, kind: BoundaryKind::RoadEdge, line: line(&[(-60.0, 10.5), (15.0, 10.5)]) },
        ],
    };
    Map::new(layers)
}

pub fn agent(token: &str, kind: AgentKind, x: f64, y: f64, heading: f64, length: f64, width: f64) -> Agent {
    let p = g(x, y);
    Agent {
        track_token: token.into(),
        kind,
        pose: Pose2::new(p.x, p.y, heading + WORLD.heading),
        length,
        width,
        height: 1.5,
        velocity: Point2::new(0.0, 0.0),
    }
}

/// The ego's road-frame x at frame `i` of 12 (4 history, 8 future): 4 m/s to the stop line, then slowing.
fn ego_x(i: usize) -> f64 {
    let t = i as f64 - 3.0;
    if t <= 0.0 {
        2.0 * t
    } else {
        // Decelerating: reaches 16 m at frame 11.
        16.0 * (1.0 - (1.0 - t / 8.0).powi(2))
    }
}

pub fn scene() -> Scene {
    let frames = (0..12)
        .map(|i| {
            let p = g(ego_x(i), EGO_ROAD.y);
            let ego = EgoStatus {
                pose: Pose2::new(p.x, p.y, WORLD.heading),
                velocity: Point2::new(4.0, 0.0),
                acceleration: Point2::new(0.0, 0.0),
                driving_command: DrivingCommand::Straight,
            };
            Frame {
                token: format!("{i:016x}"),
                timestamp_us: i as i64 * 500_000,
                ego,
                agents: vec![
                    agent("car", AgentKind::Vehicle, 12.0, 1.75, 0.0, 4.5, 2.0),
                    agent("ped", AgentKind::Pedestrian, 16.75, 6.0, -1.5, 0.8, 0.8),
                    agent("bike", AgentKind::Bicycle, -10.0, 1.75, 0.0, 1.8, 0.7),
                    agent("cone", AgentKind::TrafficCone, 5.0, -3.1, 0.0, 0.5, 0.5),
                ],
                traffic_lights: vec![
                    TrafficLightStatus { lane_connector_id: 100, state: LightState::Red },
                    TrafficLightStatus { lane_connector_id: 101, state: LightState::Green },
                    TrafficLightStatus { lane_connector_id: 102, state: LightState::Green },
                ],
                roadblock_ids: vec![1, 3],
                images: Default::default(),
                teacher_images: Default::default(),
            }
        })
        .collect();
    Scene {
        token: "0000000000000003".into(),
        log_name: "test-log".into(),
        map_name: "test-town".into(),
        num_history_frames: 4,
        num_future_frames: 8,
        frames,
        cameras: vec![],
        situations: vec![Situation::RedLight, Situation::PedestrianCrossing],
    }
}

/// A city grid for timing: `n × n` signalized intersections 80 m apart around the road-frame origin, each road
/// with a roadblock, two lanes per direction, boundaries and walkways sampled every metre (as nuPlan's are),
/// crosswalks and twelve curved lane connectors per intersection; plus 80 agents in the scene's frames.
pub fn city(n: i32) -> (Scene, Map) {
    let spacing = 80.0;
    let half = 7.0;
    let mut l = MapLayers { name: "city".into(), ..MapLayers::default() };
    let mut id = 1000u64;
    let mut next = || {
        id += 1;
        id
    };
    let dense = |pts: &[(f64, f64)]| line(pts).resample(1.0);
    let dense_rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
        let ring = line(&[(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]).resample(1.0);
        let mut pts = ring.points().to_vec();
        pts.pop();
        Polygon::new(pts)
    };
    for i in -n..=n {
        for j in -n..=n {
            let (cx, cy) = (i as f64 * spacing, j as f64 * spacing);
            l.intersections.push(Intersection {
                id: next(),
                polygon: dense_rect(cx - half, cy - half, cx + half, cy + half),
                signalized: true,
            });
            for k in 0..12 {
                let a = k as f64 * std::f64::consts::TAU / 12.0;
                let pts: Vec<(f64, f64)> = (0..20)
                    .map(|s| {
                        let t = s as f64 / 19.0;
                        (
                            cx + half * (a.cos() * (1.0 - 2.0 * t)) + t * (1.0 - t) * 4.0,
                            cy + half * (a.sin() * (1.0 - t)),
                        )
                    })
                    .collect();
                let cid = next();
                l.lane_connectors.push(LaneConnector {
                    id: cid,
                    roadblock_connector_id: 0,
                    from_lane: 0,
                    to_lane: 0,
                    turn: TurnType::Straight,
                    polygon: dense_rect(cx - 1.0, cy - 1.0, cx + 1.0, cy + 1.0),
                    baseline: line(&pts),
                    speed_limit_mps: None,
                    intersection_id: None,
                    stop_line_ids: vec![],
                });
            }
            for (x0, y0, x1, y1) in
                [(cx - half - 3.0, cy - half, cx - half, cy + half), (cx + half, cy - half, cx + half + 3.0, cy + half)]
            {
                l.crosswalks.push(Area { id: next(), polygon: dense_rect(x0, y0, x1, y1) });
            }
            // The road east of this intersection, along x, and the road north of it, along y.
            for (dx, dy) in [(1.0, 0.0), (0.0, 1.0)] {
                let (x0, x1) = (cx + dx * half - dy * half, cx + dx * (spacing - half) + dy * half);
                let (y0, y1) = (cy + dy * half - dx * half, cy + dy * (spacing - half) + dx * half);
                l.roadblocks.push(Roadblock {
                    id: next(),
                    polygon: dense_rect(x0, y0, x1, y1),
                    lane_ids: vec![],
                    incoming: vec![],
                    outgoing: vec![],
                });
                for w in [-7.0, -3.5, 0.0, 3.5] {
                    let (ax, ay, bx, by) =
                        if dx > 0.0 { (x0, cy + w, x1, cy + w + 3.5) } else { (cx + w, y0, cx + w + 3.5, y1) };
                    let base = if dx > 0.0 {
                        dense(&[(ax, ay + 1.75), (bx, ay + 1.75)])
                    } else {
                        dense(&[(ax + 1.75, ay), (ax + 1.75, by)])
                    };
                    l.lanes.push(Lane {
                        id: next(),
                        roadblock_id: 0,
                        index: 0,
                        polygon: dense_rect(ax, ay, bx, by),
                        baseline: base,
                        speed_limit_mps: None,
                        left_boundary_id: 0,
                        right_boundary_id: 0,
                        left_neighbor: None,
                        right_neighbor: None,
                        outgoing_connectors: vec![],
                        incoming_connectors: vec![],
                    });
                }
                for (w, kind) in [
                    (-7.0, BoundaryKind::RoadEdge),
                    (-3.5, BoundaryKind::LaneDivider),
                    (0.0, BoundaryKind::Median),
                    (3.5, BoundaryKind::LaneDivider),
                    (7.0, BoundaryKind::RoadEdge),
                ] {
                    let pts = if dx > 0.0 { [(x0, cy + w), (x1, cy + w)] } else { [(cx + w, y0), (cx + w, y1)] };
                    l.boundaries.push(Boundary { id: next(), kind, line: dense(&pts) });
                }
                for w in [-10.0, 7.0] {
                    let poly = if dx > 0.0 {
                        dense_rect(x0, cy + w, x1, cy + w + 3.0)
                    } else {
                        dense_rect(cx + w, y0, cx + w + 3.0, y1)
                    };
                    l.walkways.push(Area { id: next(), polygon: poly });
                }
            }
        }
    }
    let lights: Vec<TrafficLightStatus> = l
        .lane_connectors
        .iter()
        .enumerate()
        .map(|(k, c)| TrafficLightStatus {
            lane_connector_id: c.id,
            state: [LightState::Red, LightState::Green, LightState::Yellow][k % 3],
        })
        .collect();
    let mut s = scene();
    for f in &mut s.frames {
        f.traffic_lights = lights.clone();
        f.agents = (0..80)
            .map(|k| {
                let kind = [AgentKind::Vehicle, AgentKind::Pedestrian, AgentKind::Bicycle, AgentKind::Barrier][k % 4];
                let x = -70.0 + (k as f64 * 37.0) % 140.0;
                let y = -5.0 + (k as f64 * 11.0) % 10.0;
                agent(&format!("a{k}"), kind, x, y, 0.1 * k as f64, 4.0, 1.8)
            })
            .collect();
    }
    (s, Map::new(l))
}
