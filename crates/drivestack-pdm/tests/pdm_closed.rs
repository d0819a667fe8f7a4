//! PDM-Closed against the official metric caches of the navsim fixture (`tests/reference/navsim/`, trimmed
//! from the project's navsim reference: the inputs PDM-Closed reads and its `pdm_reference` output).

use drivestack_pdm::cache::{AgentType, MapObject};
use drivestack_pdm::closed::{plan, starting_lane, PdmClosedConfig, PdmClosedInput, RouteLane, TrackedObject};
use drivestack_scene::geom::Pose2;
use serde::Deserialize;

#[derive(Deserialize)]
struct Lane {
    id: String,
    speed_limit_mps: f64,
    baseline: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
struct Object {
    track_token: String,
    #[serde(rename = "type")]
    kind: AgentType,
    x: f64,
    y: f64,
    heading: f64,
    length: f64,
    width: f64,
    vx: f64,
    vy: f64,
}

#[derive(Deserialize)]
struct Token {
    token: String,
    t0_us: i64,
    map_index: usize,
    ego_state: serde_json::Map<String, serde_json::Value>,
    objects: Vec<Object>,
    red_lane_connectors: Vec<String>,
    pdm_reference: Vec<[f64; 4]>,
}

#[derive(Deserialize)]
struct Fixture {
    maps: Vec<Vec<MapObject>>,
    centerline: Vec<[f64; 3]>,
    route_lane_ids: Vec<String>,
    lanes: Vec<Lane>,
    tokens: Vec<Token>,
}

fn fixture() -> Fixture {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/navsim/pdm_closed.json");
    serde_json::from_str(&std::fs::read_to_string(p).expect("fixture")).expect("fixture json")
}

/// nuPlan baseline headings: direction to the next vertex, the last repeats the one before.
fn baseline(points: &[[f64; 2]]) -> Vec<[f64; 3]> {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = if i + 1 < n { (points[i], points[i + 1]) } else { (points[i - 1], points[i]) };
            [points[i][0], points[i][1], (b[1] - a[1]).atan2(b[0] - a[0])]
        })
        .collect()
}

fn input(f: &Fixture, t: &Token) -> PdmClosedInput {
    let e = |k: &str| t.ego_state[k].as_f64().expect("ego field");
    let ego = [
        e("x"),
        e("y"),
        e("heading"),
        e("vx"),
        e("vy"),
        e("ax"),
        e("ay"),
        e("tire_steering_angle"),
        e("tire_steering_rate"),
        e("angular_velocity"),
        e("angular_acceleration"),
    ];
    let map = f.maps[t.map_index].clone();
    let baselines: Vec<Vec<[f64; 3]>> = f.lanes.iter().map(|l| baseline(&l.baseline)).collect();
    let lanes: Vec<RouteLane> =
        f.lanes.iter().zip(&baselines).map(|(l, b)| RouteLane { id: &l.id, baseline: b }).collect();
    let start = starting_lane(Pose2::new(ego[0], ego[1], ego[2]), &map, &lanes).expect("a starting lane");
    PdmClosedInput {
        t0_us: t.t0_us,
        ego,
        map,
        route_lane_ids: f.route_lane_ids.clone(),
        centerline: f.centerline.clone(),
        speed_limit_mps: Some(f.lanes[start].speed_limit_mps),
        objects: t
            .objects
            .iter()
            .map(|o| TrackedObject {
                token: o.track_token.clone(),
                kind: o.kind,
                x: o.x,
                y: o.y,
                heading: o.heading,
                length: o.length,
                width: o.width,
                vx: o.vx,
                vy: o.vy,
            })
            .collect(),
        red_lane_connectors: t.red_lane_connectors.clone(),
    }
}

#[test]
fn pdm_closed_reproduces_the_official_reference_trajectories() {
    let f = fixture();
    assert_eq!(f.tokens.len(), 25);
    let mut report = Vec::new();
    let mut worst: f64 = 0.0;
    for t in &f.tokens {
        let out = plan(&input(&f, t), &PdmClosedConfig::default()).expect("plan");
        assert_eq!(out.trajectory.len(), 51);
        assert_eq!(out.scores.len(), 15);
        let mut d: f64 = 0.0;
        for (a, b) in out.trajectory.iter().zip(&t.pdm_reference) {
            assert_eq!(a[0], b[0], "{}: time column", t.token);
            for c in 1..4 {
                d = d.max((a[c] - b[c]).abs());
            }
        }
        worst = worst.max(d);
        report.push(format!("{} best {} max|Δ| {:.3e}", t.token, out.best, d));
    }
    println!("{}", report.join("\n"));
    assert!(worst <= 1e-8, "worst deviation {worst:e}:\n{}", report.join("\n"));
}
