//! Ready-made scoring workloads for `drivestack bench score` (no benchmark framework: the caller times them).
//!
//! [`bench_cache`] is a metric cache with a real-sized map (a 400 m four-lane road with an intersection, on the
//! reference scenarios' layout), 40 moving agents and a red light; [`bench_proposals`] gives N distinct
//! plausible trajectories (speed and lateral-offset variations) to score against it in one batch.
//!
//! The proposals keep heading 0 at every pose, so all their reference headings have `cos² + sin² = 1` exactly
//! and the LQR's velocity fit reuses one shared factorisation (see [`crate::lqr`]); curved plans factorise
//! that matrix per proposal and cost about 10–15 % more per proposal (`examples/profile_batch.rs` times both).

use crate::cache::{
    AgentTrack, AgentType, EgoState, HistoryState, MapObject, MapObjectType, MetricCache, RedState, TrafficLight,
};

fn rect(token: &str, kind: MapObjectType, x0: f64, y0: f64, x1: f64, y1: f64) -> MapObject {
    MapObject {
        token: token.into(),
        kind,
        polygon: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]],
        holes: None,
    }
}

/// A deterministic metric cache of realistic size for timing (not a reference case).
pub fn bench_cache() -> MetricCache {
    let mut map = Vec::new();
    for seg in 0..8 {
        let x0 = -100.0 + seg as f64 * 50.0;
        let x1 = x0 + 50.0;
        if (2..3).contains(&seg) {
            map.push(rect(&format!("I{seg}"), MapObjectType::Intersection, x0, -7.0, x1, 7.0));
            map.push(rect(&format!("C{seg}a"), MapObjectType::LaneConnector, x0, 0.0, x1, 3.5));
            map.push(rect(&format!("C{seg}b"), MapObjectType::LaneConnector, x0, 3.5, x1, 7.0));
            map.push(rect(&format!("C{seg}o"), MapObjectType::LaneConnector, x0, -7.0, x1, 0.0));
            continue;
        }
        map.push(rect(&format!("RB{seg}"), MapObjectType::Roadblock, x0, 0.0, x1, 7.0));
        map.push(rect(&format!("L{seg}a"), MapObjectType::Lane, x0, 0.0, x1, 3.5));
        map.push(rect(&format!("L{seg}b"), MapObjectType::Lane, x0, 3.5, x1, 7.0));
        map.push(rect(&format!("RO{seg}"), MapObjectType::Roadblock, x0, -7.0, x1, 0.0));
        map.push(rect(&format!("O{seg}"), MapObjectType::Lane, x0, -7.0, x1, 0.0));
    }
    let route_lane_ids: Vec<String> = map
        .iter()
        .filter(|m| m.kind.is_lane() && !m.token.starts_with('O') && !m.token.ends_with('o'))
        .map(|m| m.token.clone())
        .collect();
    let centerline: Vec<[f64; 3]> = (0..=400).map(|i| [-100.0 + i as f64, 1.75, 0.0]).collect();
    let ego = EgoState { x: 0.0, y: 1.75, heading: 0.0, vx: 8.0, vy: 0.0, ax: 0.0, ay: 0.0 };
    let ego_history = Some(
        [-1.5, -1.0, -0.5, 0.0]
            .iter()
            .map(|&dt| HistoryState { dt, x: 8.0 * dt, y: 1.75, heading: 0.0, vx: 8.0, vy: 0.0, ax: 0.0, ay: 0.0 })
            .collect(),
    );
    let mut agents = Vec::new();
    for i in 0..40 {
        let lane_y = [1.75, 5.25, -3.5][i % 3];
        let x0 = -80.0 + 9.0 * i as f64;
        let v = if lane_y < 0.0 { -7.0 } else { 5.0 + (i % 5) as f64 };
        let heading = if v < 0.0 { std::f64::consts::PI } else { 0.0 };
        let states = (0..51).map(|t| Some([x0 + v * 0.1 * t as f64, lane_y, heading, v, 0.0])).collect::<Vec<_>>();
        agents.push(AgentTrack {
            token: format!("agent{i}"),
            kind: AgentType::Vehicle,
            length: 4.5,
            width: 1.9,
            height: 1.6,
            states,
        });
    }
    let pdm_reference = (0..=40).map(|k| [k as f64 * 0.1, 0.8 * k as f64, 1.75, 0.0]).collect();
    MetricCache {
        t0_us: 1_630_000_000_123_457,
        ego,
        ego_history,
        map,
        route_lane_ids,
        centerline,
        traffic_lights: vec![TrafficLight {
            lane_connector_id: "C2a".into(),
            red: RedState::Constant(true),
            polygon: None,
        }],
        agents,
        pdm_reference,
        human_trajectory: Some(constant_speed(8.0, 0.0)),
        trajectory: constant_speed(8.0, 0.0),
        prev: None,
        tags: None,
    }
}

fn constant_speed(v: f64, lateral: f64) -> Vec<[f64; 3]> {
    (1..=8)
        .map(|k| {
            let t = k as f64 * 0.5;
            let s = (t / 4.0).min(1.0);
            [v * t, lateral * s * s * (3.0 - 2.0 * s), 0.0]
        })
        .collect()
}

/// `n` distinct trajectories: speeds 2 … 14 m/s and lateral shifts −3 … 3 m, deterministic.
pub fn bench_proposals(n: usize) -> Vec<Vec<[f64; 3]>> {
    (0..n)
        .map(|i| {
            let v = 2.0 + 12.0 * ((i * 37) % 101) as f64 / 100.0;
            let lat = -3.0 + 6.0 * ((i * 53) % 97) as f64 / 96.0;
            constant_speed(v, lat)
        })
        .collect()
}

/// One benchmark figure.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFigure {
    /// `score_batch_256` or `score_single_human_filter`.
    pub name: &'static str,
    pub value: f64,
    /// `proposals/s` or `ms`.
    pub unit: &'static str,
}

/// Times the two figures of `drivestack bench score` on [`bench_cache`], each for at least `min_seconds`:
/// `score_batch_256` (256 proposals scored in one batch against one prepared cache, v2 with the human filter,
/// on rayon's global pool — set `RAYON_NUM_THREADS` to fix the core count; proposals per second, the
/// preparation of the cache included once per batch) and
/// `score_single_human_filter` (one trajectory scored from the metric cache, preparation included, ms).
pub fn bench_cases(min_seconds: f64) -> crate::Result<Vec<BenchFigure>> {
    use crate::score::{PreparedCache, V2Options};
    use std::time::Instant;
    let cache = bench_cache();
    let proposals = bench_proposals(256);
    let opts = V2Options { human_filter: true };
    let (mut n, start) = (0usize, Instant::now());
    while n == 0 || start.elapsed().as_secs_f64() < min_seconds {
        let p = PreparedCache::new(&cache)?;
        let r = p.score_v2_batch(&proposals, opts)?;
        n += r.len();
    }
    let batch = n as f64 / start.elapsed().as_secs_f64();
    let (mut m, start) = (0usize, Instant::now());
    while m == 0 || start.elapsed().as_secs_f64() < min_seconds {
        let p = PreparedCache::new(&cache)?;
        std::hint::black_box(p.score_v2(&cache.trajectory, opts)?);
        m += 1;
    }
    let single_ms = start.elapsed().as_secs_f64() * 1e3 / m as f64;
    Ok(vec![
        BenchFigure { name: "score_batch_256", value: batch, unit: "proposals/s" },
        BenchFigure { name: "score_single_human_filter", value: single_ms, unit: "ms" },
    ])
}
