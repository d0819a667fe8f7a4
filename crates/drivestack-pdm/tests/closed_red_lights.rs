//! PDM-Closed and traffic lights, on a small hand-built road: a 100 m lane, a 20 m lane connector through an
//! intersection, a 100 m lane beyond it, all along +x and 4 m wide. navsim's `PDMObservation` turns every RED
//! light of an on-route lane connector (as of the planning frame) into a static obstacle with the connector's
//! polygon; the IDM stops short of it (`ego_polygon.distance(connector)`, zero rear length, zero velocity);
//! a red connector the ego is already `within` is a collided track and is ignored. Lights that are not red now
//! (green, or yellow: OpenScene only records `is_red`) are not obstacles, even when they turn red within the
//! horizon; that is what makes PDM-Closed fail TLC when it starts from a stop line during yellow.

use drivestack_pdm::cache::{MapObject, MapObjectType};
use drivestack_pdm::closed::{plan, PdmClosedConfig, PdmClosedInput, PdmClosedOutput};
use drivestack_scene::geom::{Point2, Polygon, Pose2};
use drivestack_scene::PACIFICA;

/// Start and end (x) of the signalised lane connector.
const CONNECTOR: (f64, f64) = (100.0, 120.0);
const HALF_WIDTH: f64 = 2.0;

fn rect(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<[f64; 2]> {
    vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
}

fn object(token: &str, kind: MapObjectType, polygon: Vec<[f64; 2]>) -> MapObject {
    MapObject { token: token.to_string(), kind, polygon, holes: None }
}

/// The road, plus a crossing connector `X` (x 106 … 110, y −10 … 10) that is not on the route.
fn map() -> Vec<MapObject> {
    let (c0, c1) = CONNECTOR;
    vec![
        object("R1", MapObjectType::Roadblock, rect(0.0, c0, -HALF_WIDTH, HALF_WIDTH)),
        object("L1", MapObjectType::Lane, rect(0.0, c0, -HALF_WIDTH, HALF_WIDTH)),
        object("I", MapObjectType::Intersection, rect(c0, c1, -10.0, 10.0)),
        object("C", MapObjectType::LaneConnector, rect(c0, c1, -HALF_WIDTH, HALF_WIDTH)),
        object("X", MapObjectType::LaneConnector, rect(106.0, 110.0, -10.0, 10.0)),
        object("R2", MapObjectType::Roadblock, rect(c1, 220.0, -HALF_WIDTH, HALF_WIDTH)),
        object("L2", MapObjectType::Lane, rect(c1, 220.0, -HALF_WIDTH, HALF_WIDTH)),
    ]
}

/// PDM-Closed from rear axle `x` (on y = 0, heading +x) at speed `v`, with the given red connectors.
fn run(x: f64, v: f64, red: &[&str]) -> PdmClosedOutput {
    let input = PdmClosedInput {
        t0_us: 1_000_000,
        ego: [x, 0.0, 0.0, v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        map: map(),
        route_lane_ids: vec!["L1".into(), "C".into(), "L2".into()],
        centerline: (0..=220).map(|i| [i as f64, 0.0, 0.0]).collect(),
        speed_limit_mps: Some(10.0),
        objects: Vec::new(),
        red_lane_connectors: red.iter().map(|s| s.to_string()).collect(),
    };
    plan(&input, &PdmClosedConfig::default()).expect("PDM-Closed plans on the test road")
}

fn connector_polygon() -> Polygon {
    let (c0, c1) = CONNECTOR;
    Polygon::new(rect(c0, c1, -HALF_WIDTH, HALF_WIDTH).into_iter().map(|[x, y]| Point2::new(x, y)).collect())
}

/// Whether the footprint at output row `k` (0.1 s steps) touches the signalised connector.
fn in_connector(out: &PdmClosedOutput, k: usize) -> bool {
    let r = out.trajectory[k];
    PACIFICA.footprint(Pose2::new(r[1], r[2], r[3])).polygon().intersects(&connector_polygon())
}

fn front_bumper_x(out: &PdmClosedOutput, k: usize) -> f64 {
    out.trajectory[k][1] + PACIFICA.front_length
}

#[test]
fn stops_before_a_red_connector_ahead() {
    // Front bumper 26 m before the connector at 10 m/s: 1.9 m/s² stops it, within the IDM's 3 m/s².
    let out = run(70.0, 10.0, &["C"]);
    assert_eq!(out.trajectory.len(), 51);
    for k in 0..out.trajectory.len() {
        assert!(!in_connector(&out, k), "row {k} enters the red connector: {:?}", out.trajectory[k]);
    }
    // Creeping (< 1 m/s) at the end, a couple of metres before the connector (the IDM closes the last metres
    // slowly towards its 1 m minimum gap).
    let (a, b) = (out.trajectory[49][1], out.trajectory[50][1]);
    assert!((b - a).abs() < 0.1, "still fast at 5 s: {a} → {b}");
    let gap = CONNECTOR.0 - front_bumper_x(&out, 50);
    assert!((0.3..3.0).contains(&gap), "{gap} m before the connector at 5 s");
    // The IDM brakes: no proposal keeps the initial speed for the first second.
    let first_second = out.trajectory[10][1] - out.trajectory[0][1];
    assert!(first_second < 9.8, "{first_second} m in the first second from 10 m/s");
}

#[test]
fn a_light_that_is_not_red_now_is_no_obstacle() {
    // Green or yellow now (PDM-Closed only gets the lights that are red at the planning frame): it drives
    // into the connector within 5 s, whatever the light does later.
    let out = run(70.0, 10.0, &[]);
    let first = (0..out.trajectory.len()).find(|&k| in_connector(&out, k)).expect("enters the connector");
    assert!((20..=35).contains(&first), "enters the connector at row {first}");
    // From a stop 1.5 m before the connector (the synthetic-world failures), it enters within 2.5 s.
    let x = CONNECTOR.0 - 1.5 - PACIFICA.front_length;
    let out = run(x, 0.0, &[]);
    let first = (0..out.trajectory.len()).find(|&k| in_connector(&out, k)).expect("enters the connector");
    assert!(first <= 25, "enters the connector at row {first}");
    // The same start with the light red stays out.
    let out = run(x, 0.0, &["C"]);
    assert!((0..out.trajectory.len()).all(|k| !in_connector(&out, k)));
}

#[test]
fn red_connectors_off_the_route_are_ignored() {
    // `X` crosses the path at x 106 … 110 but is not a route lane: its red light is not an obstacle.
    let out = run(70.0, 10.0, &["X"]);
    assert!(front_bumper_x(&out, 50) > 112.0, "stopped for an off-route light: {:?}", out.trajectory[50]);
    // A red connector id that the map does not hold is ignored as well.
    let out = run(70.0, 10.0, &["nowhere"]);
    assert!(front_bumper_x(&out, 50) > 112.0);
}

#[test]
fn a_red_connector_under_the_bumper_holds_the_ego_and_one_it_is_within_is_ignored() {
    // The front bumper is 1 m into the red connector (not `within` it): distance 0, the IDM brakes at once.
    let x = CONNECTOR.0 + 1.0 - PACIFICA.front_length;
    let out = run(x, 2.0, &["C"]);
    let moved = out.trajectory[50][1] - out.trajectory[0][1];
    assert!(moved < 1.5, "moved {moved} m with a red connector under the bumper");
    // The whole footprint inside the red connector: a collided track, ignored by the leading-agent search, so
    // the fastest proposal (centerline, 1.0 × the speed limit) speeds up. (Every proposal has TLC 0 here, so
    // all score 0 and argmax picks proposal 0, the slowest policy: it does not stop either.)
    let x = CONNECTOR.0 + 2.0 + PACIFICA.rear_length;
    let out = run(x, 5.0, &["C"]);
    let fastest = &out.simulated[4];
    let moved = fastest[40][0] - fastest[0][0];
    assert!(moved > 24.0, "the fastest proposal moved only {moved} m although the ego is within the red light");
    assert!(out.scores.iter().all(|&s| s == 0.0) && out.best == 0);
    let moved = out.trajectory[50][1] - out.trajectory[0][1];
    assert!(moved > 8.0, "moved only {moved} m");
}
