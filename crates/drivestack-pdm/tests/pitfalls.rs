//! One test per pitfall of PDMS.md §10.

mod common;
use common::*;
use drivestack_pdm::cache::{AgentTrack, AgentType, MapObject, MapObjectType};
use drivestack_pdm::comfort::{comfort_checks, comfort_checks_v1, extended_comfort};
use drivestack_pdm::context::DrivableMap;
use drivestack_pdm::interp::history_states;
use drivestack_pdm::savgol::{phase_unwrap, Savgol};
use drivestack_pdm::state::{idx, State};
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::geom::Point2;

fn cv_free() -> MetricCache {
    MetricCache::read(scenario_path("cv_free")).expect("reads")
}

fn rect(token: &str, kind: MapObjectType, x0: f64, y0: f64, x1: f64, y1: f64) -> MapObject {
    MapObject { token: token.into(), kind, polygon: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]], holes: None }
}

fn states_with(f: impl Fn(usize, &mut State)) -> Vec<State> {
    (0..41)
        .map(|t| {
            let mut s = [0.0; 11];
            s[idx::X] = 0.8 * t as f64;
            s[idx::VX] = 8.0;
            f(t, &mut s);
            s
        })
        .collect()
}

const OFF: V2Options = V2Options { human_filter: false };

#[test]
fn pitfall_even_window_savgol_has_a_half_sample_shift() {
    let q = |t: f64| 0.25 * t * t - t + 2.0;
    let x: Vec<f64> = (0..41).map(|i| q(i as f64)).collect();
    let y = Savgol::new(41, 8, 2, 0, 1.0).apply(&x);
    for (i, v) in y.iter().enumerate() {
        let at = if (4..37).contains(&i) { i as f64 + 0.5 } else { i as f64 };
        assert!((v - q(at)).abs() < 1e-9, "output {i} is the fit at {at} (interior: i + 0.5, edges: i)");
    }
}

#[test]
fn pitfall_yaw_windows_are_5_and_yaw_accel_polyorders_differ() {
    // A 0.6 s turn at 1.3 rad/s: a 5-sample window sees the full rate (> 0.95), a 15-sample one would not.
    let s = states_with(|t, s| s[idx::HEADING] = 1.3 * 0.1 * (t.clamp(15, 21) - 15) as f64);
    let h: Vec<f64> = s.iter().map(|s| s[idx::HEADING]).collect();
    let w15 = Savgol::new(41, 15, 2, 1, 0.1).apply(&h);
    assert!(w15.iter().all(|v| v.abs() < 0.95), "a window of 15 would pass");
    assert!(!comfort_checks(&s)[5], "yaw rate (window 5) fails");
    // EC's yaw acceleration uses polyorder 2 (HC: 3); they differ at the edges of a cubic heading.
    let cur = states_with(|t, s| s[idx::HEADING] = 1e-3 * (t as f64 * 0.1).powi(3) * 10.0);
    let prev = states_with(|_, _| {});
    let rms = extended_comfort(&cur, &prev, 500_000).expect("adjacent frames");
    let a: Vec<f64> = phase_unwrap(&cur[..36].iter().map(|s| s[idx::HEADING]).collect::<Vec<_>>());
    let rms_of = |order: usize| {
        let y = Savgol::new(36, 5, order, 2, 0.1).apply(&a);
        (y.iter().map(|v| v * v).sum::<f64>() / 36.0).sqrt()
    };
    assert!((rms.yaw_accel - rms_of(2)).abs() < 1e-12, "{} vs {}", rms.yaw_accel, rms_of(2));
    assert!((rms_of(2) - rms_of(3)).abs() > 1e-6, "the orders must be distinguishable here");
}

#[test]
fn pitfall_hc_drops_the_last_history_sample() {
    let c = cv_free();
    let h = history_states(c.t0_us, c.ego_history.as_ref().expect("history"));
    assert_eq!(h.len(), 14, "−1.5 … −0.2 s");
    assert!((h[13][idx::X] - (-1.6)).abs() < 1e-12, "last history state is t = −0.2 s (x = −1.6 at 8 m/s)");
    assert!((h[0][idx::X] - (-12.0)).abs() < 1e-12);
}

#[test]
fn pitfall_centre_shift_adds_to_the_longitudinal_acceleration_only() {
    // ω = 2 rad/s with zero body acceleration: d·ω² = 5.844 m/s² lands on x (fails 2.40), not on y.
    let s = states_with(|_, s| s[idx::YAW_RATE] = 2.0);
    let c = comfort_checks(&s);
    assert!(!c[0], "lon accel fails");
    assert!(c[1], "lat accel untouched (5.844 on y would fail 4.89)");
    assert!(comfort_checks_v1(&s)[0], "v1.1 has no centre shift");
}

#[test]
fn pitfall_first_appearance_velocity_but_current_polygon() {
    // An agent alongside the ego (own lane, lateral contact) is moving at its first sighting (step 1) and
    // reports zero velocity afterwards. First appearance → ACTIVE_LATERAL in the own lane → not at fault.
    let mut c = cv_free();
    c.human_trajectory = None;
    let states = (0..51)
        .map(|t| {
            (t >= 1).then(|| {
                let v = if t == 1 { 8.0 } else { 0.0 };
                [1.461 + 0.8 * t as f64, 2.0, 0.0, v, 0.0]
            })
        })
        .collect();
    c.agents = vec![AgentTrack {
        token: "side".into(),
        kind: AgentType::Vehicle,
        length: 2.0,
        width: 2.0,
        height: 1.5,
        states,
    }];
    let p = PreparedCache::new(&c).expect("prepares");
    let r = p.score_v2(&c.trajectory, OFF).expect("scores");
    assert!(!r.eval.contacts.is_empty(), "the boxes touch (current-step polygons)");
    assert_eq!(r.scores.nc, 1.0, "moving at first appearance: lateral, not at fault");
    // The same agent stopped at its first sighting is a stopped track → at fault.
    let mut c2 = c.clone();
    if let Some(Some(s)) = c2.agents[0].states.get_mut(1) {
        s[3] = 0.0;
    }
    let r2 = PreparedCache::new(&c2).expect("prepares").score_v2(&c2.trajectory, OFF).expect("scores");
    assert_eq!(r2.scores.nc, 0.0);
}

#[test]
fn pitfall_lk_keeps_its_counter_inside_intersections() {
    // Centre 1 m off the centerline all the way; an intersection from x = 10 to 20 interrupts the run:
    // 11 steps before, 17 after. Kept counter → 28 ≥ 20 → LK 0 (a reset would give 17 → LK 1).
    let mut c = cv_free();
    c.human_trajectory = None;
    c.map = vec![
        rect("RB_A", MapObjectType::Roadblock, -60.0, -1.75, 10.0, 5.25),
        rect("A1", MapObjectType::Lane, -60.0, -1.75, 10.0, 1.75),
        rect("I", MapObjectType::Intersection, 10.0, -1.75, 20.0, 5.25),
        rect("C1", MapObjectType::LaneConnector, 10.0, -1.75, 20.0, 1.75),
        rect("RB_B", MapObjectType::Roadblock, 20.0, -1.75, 160.0, 5.25),
        rect("B1", MapObjectType::Lane, 20.0, -1.75, 160.0, 1.75),
    ];
    c.route_lane_ids = vec!["A1".into(), "C1".into(), "B1".into()];
    for p in c.centerline.iter_mut() {
        p[1] = -1.0;
    }
    let p = PreparedCache::new(&c).expect("prepares");
    let r = p.score_v2(&c.trajectory, OFF).expect("scores");
    let inside: Vec<usize> = (0..41).filter(|&t| r.eval.ego_areas[t].center_in_intersection).collect();
    assert_eq!((inside[0], *inside.last().expect("some")), (11, 23));
    assert_eq!(r.scores.lk, 0.0);
}

#[test]
fn pitfall_ep_v2_unmasked_and_clipped_v1_masked() {
    // The model drives 40 m through off-road space (DAC 0) while the PDM reference makes 32 m.
    let mut c = cv_free();
    c.human_trajectory = None;
    c.map.push(rect("OFF", MapObjectType::Lane, -60.0, -20.0, 160.0, -5.25));
    c.trajectory = (1..=8).map(|k| [5.0 * k as f64, 0.0, 0.0]).collect();
    c.map.retain(|m| m.token != "RB_B" && m.token != "I");
    let p = PreparedCache::new(&c).expect("prepares");
    let r = p.score_v2(&c.trajectory, OFF).expect("scores");
    assert_eq!(r.scores.dac, 0.0);
    assert!(r.eval.progress_raw > p.pdm_eval_v2().progress_raw, "raw / norm > 1 before clipping");
    assert_eq!(r.scores.ep, 1.0, "v2: unmasked raw progress, clipped to 1");
    assert_eq!(p.score_v1(&c.trajectory).expect("v1").ep, 0.0, "v1: masked by DAC");
    // Best masked progress ≤ 5 m → EP = 1 for both versions.
    let mut s = cv_free();
    s.human_trajectory = None;
    s.ego.vx = 0.0;
    s.pdm_reference = (0..=40).map(|k| [k as f64 * 0.1, 0.0, 0.0, 0.0]).collect();
    s.trajectory = (1..=8).map(|k| [0.4 * k as f64, 0.0, 0.0]).collect();
    let p = PreparedCache::new(&s).expect("prepares");
    let r = p.score_v2(&s.trajectory, OFF).expect("scores");
    assert!(r.eval.progress_raw > 0.5 && r.eval.progress_raw <= 5.0, "{}", r.eval.progress_raw);
    assert_eq!(r.scores.ep, 1.0);
    assert_eq!(p.score_v1(&s.trajectory).expect("v1").ep, 1.0);
}

#[test]
fn pitfall_ttc_horizon_v2_31_steps_v1_41() {
    // A parked car at x ∈ [37, 38]: the 0.9 s projection reaches it from ego step 33 on (v1 only).
    let mut c = cv_free();
    c.human_trajectory = None;
    c.agents = vec![AgentTrack {
        token: "parked".into(),
        kind: AgentType::Vehicle,
        length: 1.0,
        width: 1.8,
        height: 1.5,
        states: (0..51).map(|_| Some([37.5, 0.0, 0.0, 0.0, 0.0])).collect(),
    }];
    let p = PreparedCache::new(&c).expect("prepares");
    let r2 = p.score_v2(&c.trajectory, OFF).expect("v2");
    let r1 = p.score_v1(&c.trajectory).expect("v1");
    assert_eq!((r2.scores.ttc, r2.eval.ttc_violation_step), (1.0, None));
    assert_eq!(r1.ttc, 0.0);
    assert!(r1.eval.ttc_violation_step.is_some_and(|t| t > 31), "{:?}", r1.eval.ttc_violation_step);
    assert_eq!((r2.scores.nc, r1.nc), (1.0, 1.0), "no actual collision within 4 s");
}

#[test]
fn pitfall_ttc_uses_the_rear_axle_ddc_lk_the_centre() {
    let c = cv_free();
    let map = DrivableMap::new(&c);
    // Footprint straddling the intersection start (x = 30): centre inside, rear axle outside.
    let rear = Point2::new(29.0, 0.0);
    let center = Point2::new(30.461, 0.0);
    let corners = [
        Point2::new(33.049, 1.1485),
        Point2::new(27.873, 1.1485),
        Point2::new(27.873, -1.1485),
        Point2::new(33.049, -1.1485),
    ];
    let a = map.ego_area(&corners, center, rear);
    assert!(a.center_in_intersection && !a.rear_axle_in_intersection);
}

#[test]
fn pitfall_strict_containment_on_shared_edges() {
    let c = cv_free();
    let map = DrivableMap::new(&c);
    // RB_A and RO_A share the edge y = −1.75: a corner exactly on it is in neither → off-road.
    let on_edge = [Point2::new(5.0, 1.0), Point2::new(0.0, 1.0), Point2::new(0.0, -1.75), Point2::new(5.0, -1.0)];
    assert!(map.ego_area(&on_edge, Point2::new(2.5, 0.0), Point2::new(1.0, 0.0)).non_drivable);
    let inside = [Point2::new(5.0, 1.0), Point2::new(0.0, 1.0), Point2::new(0.0, -1.7499), Point2::new(5.0, -1.0)];
    assert!(!map.ego_area(&inside, Point2::new(2.5, 0.0), Point2::new(1.0, 0.0)).non_drivable);
    // Centre exactly on the A1/A2 edge (y = 1.75): in no on-route lane → oncoming.
    assert!(map.ego_area(&inside, Point2::new(2.5, 1.75), Point2::new(1.0, 0.0)).oncoming);
}

#[test]
fn pitfall_human_filter_only_on_an_exact_zero() {
    let c = MetricCache::read(scenario_path("static_object_collision")).expect("reads");
    let p = PreparedCache::new(&c).expect("prepares");
    let h = p.human_scores().expect("original scene");
    assert_eq!((h.nc, h.ttc), (0.5, 0.0));
    let on = p.score_v2(&c.trajectory, V2Options { human_filter: true }).expect("scores");
    assert_eq!(on.scores.nc, 0.5, "a human ½ does not trigger");
    assert_eq!(on.scores.ttc, 1.0, "a human 0 sets the model's TTC to 1");
    assert_eq!(on.raw.ttc, 0.0);
    assert_eq!(on.human_filter_changed, vec!["TTC"]);
    assert!((on.pdm_score_column - on.raw.epdms(None)).abs() < 1e-15, "pdm_score column is not recomputed");
}

#[test]
fn pitfall_v2_log_replay_drops_initial_overlaps_v1_does_not() {
    let mut c = cv_free();
    c.human_trajectory = None;
    c.agents = vec![AgentTrack {
        token: "under_ego".into(),
        kind: AgentType::Vehicle,
        length: 4.0,
        width: 1.8,
        height: 1.5,
        states: (0..51).map(|_| Some([2.0, 0.0, 0.0, 0.0, 0.0])).collect(),
    }];
    let p = PreparedCache::new(&c).expect("prepares");
    assert_eq!(p.dropped_initial_overlap_tracks(), ["under_ego".to_string()]);
    assert_eq!(p.score_v2(&c.trajectory, OFF).expect("v2").scores.nc, 1.0);
    let r1 = p.score_v1(&c.trajectory).expect("v1");
    assert_eq!((r1.nc, r1.eval.at_fault_collision_step), (0.0, Some(0)), "v1 keeps it: stopped track at t = 0");
}
