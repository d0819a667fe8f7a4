//! Logs and worlds: maps from the road-network generator, a warmed-up traffic simulation with the expert ego
//! (`expert` in the config),
//! 2 Hz frames, NAVSIM-style scenes and the train/val/test split.

use crate::config::{ConfigError, ExpertKind, WorldConfig};
use crate::ego::{EgoDriver, EgoState, RuleBasedExpert};
use crate::events::EventCounts;
use crate::pdm_expert::PdmClosedExpert;
use crate::roadnet::{self, GeneratedMap, MapConfigError};
use crate::scenes::{cut_scenes, record_frame, FrameInfo};
use crate::sim::{Sim, Violations, DT};
use crate::simmap::{path_pose, MapInput, SignalTiming, SimMap};
use drivestack_scene::{LightState, MapId, MapLayers, Scene, PACIFICA};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Why a world could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("map config: {0}")]
    Map(#[from] MapConfigError),
    #[error("log {log}: no free place for the ego on map {map}")]
    NoEgoStart { log: usize, map: String },
}

/// One simulated log: its scenes and the safety counters of its 10 Hz simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneratedLog {
    pub log_name: String,
    pub map_name: String,
    /// Index into [`World::maps`].
    pub map_index: usize,
    /// Number of 2 Hz frames recorded.
    pub frames: usize,
    pub scenes: Vec<Scene>,
    pub violations: Violations,
    /// Situations staged near the ego ([`crate::EventConfig`]).
    #[serde(default)]
    pub events: crate::EventCounts,
}

/// Log names per split.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    pub train: Vec<String>,
    pub val: Vec<String>,
    pub test: Vec<String>,
}

/// A generated world: its maps (stored once), its logs in log-index order and the split.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub maps: Vec<MapLayers>,
    pub logs: Vec<GeneratedLog>,
    pub splits: Splits,
    /// What the scene filter did, once [`crate::apply_filter`] has run (`None`: every simulated scene).
    pub filter: Option<crate::FilterReport>,
}

impl World {
    /// Every scene of every log, in log order.
    pub fn scenes(&self) -> impl Iterator<Item = &Scene> {
        self.logs.iter().flat_map(|l| l.scenes.iter())
    }
    /// The sum of the logs' counters.
    pub fn violations(&self) -> Violations {
        let mut v = Violations::default();
        for l in &self.logs {
            v.add(&l.violations);
        }
        v
    }

    /// The situations staged near the ego ([`crate::EventConfig`]), summed over logs.
    pub fn events(&self) -> EventCounts {
        let mut e = EventCounts::default();
        for l in &self.logs {
            e.add(&l.events);
        }
        e
    }
}

/// A 64-bit mix of a seed and two indices (splitmix64 finaliser over a running combination).
pub(crate) fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut x = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [a, b] {
        x = x.wrapping_add(v.wrapping_mul(0xBF58_476D_1CE4_E5B9)).wrapping_add(0x94D0_49BB_1331_11EB);
        x ^= x >> 30;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 27;
        x = x.wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
    }
    x
}

const SALT_MAP: u64 = 0x4D41_5000;
const SALT_LOG: u64 = 0x4C4F_4700;
const SALT_EGO: u64 = 0x4547_4F00;

/// The name of map `index` of a world.
pub fn map_name(seed: u64, index: usize) -> String {
    format!("synth-{seed:016x}-map{index:03}")
}

/// The name of log `index` of a world.
pub fn log_name(seed: u64, index: usize) -> String {
    format!("synth-{seed:016x}-log{index:05}")
}

/// Generates map `index` of a world.
pub fn generate_map(cfg: &WorldConfig, seed: u64, index: usize) -> Result<GeneratedMap, WorldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, SALT_MAP, index as u64));
    Ok(roadnet::generate_map(&cfg.map, &map_name(seed, index), &mut rng)?)
}

/// The generator's signal plans behind the simulation's [`SignalTiming`].
struct Signals {
    plans: Vec<roadnet::SignalPlan>,
    by_connector: BTreeMap<MapId, usize>,
    by_crosswalk: BTreeMap<MapId, Vec<usize>>,
}

impl SignalTiming for Signals {
    fn light(&self, connector: MapId, t: f64) -> Option<LightState> {
        self.by_connector.get(&connector).and_then(|&i| self.plans[i].state(connector, t))
    }
    fn is_signalized(&self, connector: MapId) -> bool {
        self.by_connector.contains_key(&connector)
    }
    fn walk_allowed(&self, crosswalk: MapId, t: f64) -> bool {
        self.by_crosswalk.get(&crosswalk).is_some_and(|v| v.iter().any(|&i| self.plans[i].walk_allowed(crosswalk, t)))
    }
}

/// The simulation's view of a generated map.
pub fn sim_map(gm: &GeneratedMap) -> SimMap {
    let mut by_connector = BTreeMap::new();
    let mut by_crosswalk: BTreeMap<MapId, Vec<usize>> = BTreeMap::new();
    for (i, p) in gm.signals.iter().enumerate() {
        for ph in &p.phases {
            for c in &ph.green_connectors {
                by_connector.insert(*c, i);
            }
            for w in &ph.walk_crosswalks {
                let v = by_crosswalk.entry(*w).or_default();
                if !v.contains(&i) {
                    v.push(i);
                }
            }
        }
    }
    SimMap::new(MapInput {
        layers: gm.layers.clone(),
        signals: Box::new(Signals { plans: gm.signals.clone(), by_connector, by_crosswalk }),
        crosswalk_paths: gm.crossings.iter().map(|c| (c.crosswalk_id, c.path.clone())).collect(),
        sidewalks: gm.sidewalk_paths.clone(),
        parking_spots: gm.parking_spots.clone(),
        shoulder_spots: gm.shoulder_spots.clone(),
        conflicts: gm.conflicts.iter().map(|c| (c.a, c.b)).collect(),
    })
}

/// Generates one log (and the map it drives on).
pub fn generate_log(cfg: &WorldConfig, seed: u64, log_index: usize) -> Result<GeneratedLog, WorldError> {
    cfg.validate()?;
    let map_index = log_index % cfg.maps;
    let gm = generate_map(cfg, seed, map_index)?;
    let map = sim_map(&gm);
    simulate_log(cfg, seed, log_index, map_index, &map)
}

/// Generates `logs` logs on `min(maps, logs)` maps, in parallel over logs; the output does not depend on the
/// number of threads. `progress` is called with the number of logs finished so far.
pub fn generate_world(
    cfg: &WorldConfig,
    seed: u64,
    logs: usize,
    progress: impl Fn(usize) + Sync,
) -> Result<World, WorldError> {
    cfg.validate()?;
    let n_maps = cfg.maps.min(logs.max(1));
    let generated: Vec<GeneratedMap> =
        (0..n_maps).into_par_iter().map(|i| generate_map(cfg, seed, i)).collect::<Result<_, _>>()?;
    let sims: Vec<SimMap> = generated.par_iter().map(sim_map).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let out: Vec<GeneratedLog> = (0..logs)
        .into_par_iter()
        .map(|i| {
            let r = simulate_log(cfg, seed, i, i % n_maps, &sims[i % n_maps]);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            progress(n);
            r
        })
        .collect::<Result<_, _>>()?;
    let splits = split_logs(cfg, seed, &out);
    Ok(World { maps: generated.into_iter().map(|g| g.layers).collect(), logs: out, splits, filter: None })
}

/// Assigns logs to train / val / test: a seeded shuffle; the test logs picked from it by
/// [`stratified_test`] (with `split.stratify` > 0; else its first ones), the val logs next in shuffle order,
/// the rest train. At least one log each for test and val when there are three logs or more. Names keep log
/// order within each split.
pub fn split_logs(cfg: &WorldConfig, seed: u64, logs: &[GeneratedLog]) -> Splits {
    let n = logs.len();
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 0x5350_4C54, n as u64));
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    let mut n_test = (cfg.split.test * n as f64).round() as usize;
    let mut n_val = (cfg.split.val * n as f64).round() as usize;
    if n >= 3 {
        n_test = n_test.max(1);
        n_val = n_val.max(1);
    }
    while n_test + n_val >= n && n_test + n_val > 0 {
        if n_val >= n_test && n_val > 0 {
            n_val -= 1;
        } else {
            n_test -= 1;
        }
    }
    if cfg.split.stratify > 0.0 {
        let test = stratified_test(logs, &order, n_test, cfg.split.stratify);
        order.retain(|i| !test.contains(i));
        order.splice(0..0, test);
    }
    let mut which = vec![0u8; n];
    for (k, &i) in order.iter().enumerate() {
        which[i] = if k < n_test {
            2
        } else if k < n_test + n_val {
            1
        } else {
            0
        };
    }
    let mut s = Splits::default();
    for (i, l) in logs.iter().enumerate() {
        match which[i] {
            2 => s.test.push(l.log_name.clone()),
            1 => s.val.push(l.log_name.clone()),
            _ => s.train.push(l.log_name.clone()),
        }
    }
    s
}

/// `k` test logs, in pick order: each pick is the log (the first of `order` among equals, logs without scenes
/// last) that most raises
/// `Σ_s min(share_s, target)` over the perception situations `s`, `share_s` the fraction of the picked logs'
/// scenes labelled `s`. Past the target a situation counts no more, so the picks go to the situations still
/// short of it; when every share is met or no log raises the sum, the pick is the log that lowers it least.
/// NAVSIM's navtest is a curated selection too (scenes filtered for difficulty and label quality); this picks
/// whole logs, so the splits still share no log.
fn stratified_test(logs: &[GeneratedLog], order: &[usize], k: usize, target: f64) -> Vec<usize> {
    let situations = drivestack_scene::Situation::PERCEPTION;
    let counts: Vec<(f64, Vec<f64>)> = logs
        .iter()
        .map(|l| {
            let c = situations
                .iter()
                .map(|s| l.scenes.iter().filter(|sc| sc.situations.contains(s)).count() as f64)
                .collect();
            (l.scenes.len() as f64, c)
        })
        .collect();
    let objective = |n: f64, c: &[f64]| -> f64 {
        if n <= 0.0 {
            return 0.0;
        }
        c.iter().map(|x| (x / n).min(target)).sum()
    };
    let mut picked = Vec::with_capacity(k);
    let mut n = 0.0;
    let mut c = vec![0.0; situations.len()];
    // Logs without scenes come last: they would never dilute the shares, so they would win every tie.
    let order: Vec<usize> = order
        .iter()
        .copied()
        .filter(|i| counts[*i].0 > 0.0)
        .chain(order.iter().copied().filter(|i| counts[*i].0 <= 0.0))
        .collect();
    for _ in 0..k.min(order.len()) {
        let mut best: Option<(f64, usize)> = None;
        for &i in order.iter().filter(|i| !picked.contains(*i)) {
            let (ni, ci) = &counts[i];
            let sum: Vec<f64> = c.iter().zip(ci).map(|(a, b)| a + b).collect();
            let j = objective(n + ni, &sum);
            if best.is_none_or(|(bj, _)| j > bj + 1e-12) {
                best = Some((j, i));
            }
        }
        let Some((_, i)) = best else { break };
        n += counts[i].0;
        for (a, b) in c.iter_mut().zip(&counts[i].1) {
            *a += b;
        }
        picked.push(i);
    }
    picked
}

/// A route for the ego from roadblock `start`: through `intersections` roadblock connectors chosen at random,
/// a left turn `left_weight` times as likely as each other way out.
fn draw_route(map: &SimMap, start: MapId, intersections: usize, left_weight: f64, rng: &mut ChaCha8Rng) -> Vec<MapId> {
    let mut route = vec![start];
    let mut rb = start;
    for _ in 0..intersections {
        let Some(block) = map.map.roadblock(rb) else { break };
        if block.outgoing.is_empty() {
            break;
        }
        let weight = |rbc: MapId| {
            let left = map
                .map
                .roadblock_connector(rbc)
                .and_then(|c| c.lane_connector_ids.first())
                .is_some_and(|lc| map.p(*lc).turn == Some(drivestack_scene::map::TurnType::Left));
            if left {
                left_weight
            } else {
                1.0
            }
        };
        let total: f64 = block.outgoing.iter().map(|o| weight(*o)).sum();
        let mut x = rng.random::<f64>() * total;
        let mut rbc = block.outgoing[block.outgoing.len() - 1];
        for o in &block.outgoing {
            x -= weight(*o);
            if x < 0.0 {
                rbc = *o;
                break;
            }
        }
        let Some(c) = map.map.roadblock_connector(rbc) else { break };
        route.push(rbc);
        route.push(c.to_roadblock);
        rb = c.to_roadblock;
    }
    route
}

/// Places the ego at a free spot on a lane that leads to an intersection, with a route; false when no spot is
/// free now. With `timed_yellow` only a start from [`yellow_timed_start`] will do.
fn place_ego(sim: &mut Sim<'_>, cfg: &WorldConfig, rng: &mut ChaCha8Rng, timed_yellow: bool) -> bool {
    let map = sim.map;
    let lanes: Vec<MapId> = map
        .pieces()
        .iter()
        .filter(|p| !p.is_connector && p.length >= 60.0 && !p.next.is_empty())
        .map(|p| p.id)
        .collect();
    if lanes.is_empty() {
        return false;
    }
    let bodies = sim.bodies();
    let is_free = |center: drivestack_scene::Point2| {
        bodies.iter().all(|b| b.center.distance(center) > if b.pedestrian { 6.0 } else { 28.0 + b.radius() })
    };
    for _ in 0..60 {
        let lane = lanes[rng.random_range(0..lanes.len())];
        let piece = map.p(lane);
        let (lo, hi) = ((piece.length - 220.0).max(3.0), piece.length - 70.0);
        if hi <= lo {
            continue;
        }
        let s = rng.random_range(lo..hi);
        let mut pose = path_pose(map, &[lane], s, 0.0);
        let center = pose.advance(PACIFICA.rear_axle_to_center()).position();
        if !is_free(center) {
            continue;
        }
        let n = rng.random_range(cfg.route_min_intersections..=cfg.route_max_intersections);
        let route = draw_route(map, piece.block, n, cfg.route_left_weight, rng);
        if route.len() < 3 {
            continue;
        }
        // Half of the time the ego starts in a lane its first turn leaves from; otherwise the route may ask
        // for a lane change first.
        let first_turn_lanes: Vec<MapId> = map
            .map
            .roadblock_connector(route[1])
            .map(|c| c.lane_connector_ids.iter().flat_map(|id| map.p(*id).prev.iter().copied()).collect())
            .unwrap_or_default();
        let mut start_lane = lane;
        if !first_turn_lanes.contains(&lane) && !first_turn_lanes.is_empty() && rng.random::<bool>() {
            let other = first_turn_lanes[rng.random_range(0..first_turn_lanes.len())];
            let q = crate::simmap::project(map.p(other), pose.position());
            let p2 = path_pose(map, &[other], q.station, 0.0);
            if is_free(p2.advance(PACIFICA.rear_axle_to_center()).position()) {
                pose = p2;
                start_lane = other;
            }
        }
        let speed = (piece.v_max * 0.6).min(7.0);
        // Close to the limit, as PDM-Closed (the scorer's progress reference) drives.
        let speed_factor = rng.random_range(0.95..=1.0);
        if timed_yellow {
            match yellow_timed_start(sim, start_lane, route[1], speed, speed_factor, rng) {
                Some(p) if is_free(p.advance(PACIFICA.rear_axle_to_center()).position()) => pose = p,
                _ => continue,
            }
        }
        let driver: Box<dyn EgoDriver> = match cfg.expert {
            ExpertKind::PdmClosed => Box::new(PdmClosedExpert::new(speed_factor)),
            ExpertKind::RuleBased => Box::new(RuleBasedExpert::new(speed_factor)),
        };
        sim.place_ego(driver, EgoState { pose, speed, acceleration: 0.0 }, route);
        return true;
    }
    false
}

/// Acceleration from the start speed that a yellow-light start assumes (m/s²): a round figure below the
/// PDM-Closed IDM's 1.5 m/s² maximum, as its IDM accelerates less the nearer it comes to the speed limit.
const TIMED_START_ACCEL: f64 = 1.0;
/// Seconds before the ego's front would reach the stop line, driving freely, at which a yellow-light start
/// turns its first signal yellow: a draw from this range (at 12–15 m/s, 18–60 m: the stop-or-go decision).
const TIMED_YELLOW_LEAD_S: (f64, f64) = (1.5, 4.0);

/// The start pose on `lane` from which the ego, starting at `speed` and accelerating at [`TIMED_START_ACCEL`]
/// up to its lane's speed, would have its front a drawn [`TIMED_YELLOW_LEAD_S`] before the stop line of its
/// connector into roadblock connector `next_block` when that connector's light next turns yellow. None: the
/// connector is not signalized, or no yellow begins within the placement's reach (70–220 m before the lane's
/// end).
fn yellow_timed_start(
    sim: &Sim<'_>,
    lane: MapId,
    next_block: MapId,
    speed: f64,
    speed_factor: f64,
    rng: &mut ChaCha8Rng,
) -> Option<drivestack_scene::Pose2> {
    let map = sim.map;
    let piece = map.p(lane);
    let c = *piece.next.iter().find(|c| map.p(**c).block == next_block)?;
    map.light(c, sim.t)?;
    let yellow = |tau: f64| map.light(c, sim.t + tau) == Some(LightState::Yellow);
    let onset = (1..300).map(|i| i as f64 * 0.1).find(|tau| yellow(*tau) && !yellow(*tau - 0.1))?;
    let arrive = onset + rng.random_range(TIMED_YELLOW_LEAD_S.0..TIMED_YELLOW_LEAD_S.1);
    let v_cap = piece.v_max.min(15.0) * speed_factor;
    let dist = crate::motion::distance_in(arrive, speed, TIMED_START_ACCEL, v_cap);
    if !(70.0..=220.0).contains(&dist) {
        return None;
    }
    let s = piece.length - PACIFICA.front_length - dist;
    (s >= 3.0).then(|| path_pose(map, &[lane], s, 0.0))
}

/// Simulates one log on a prepared map.
pub fn simulate_log(
    cfg: &WorldConfig,
    seed: u64,
    log_index: usize,
    map_index: usize,
    map: &SimMap,
) -> Result<GeneratedLog, WorldError> {
    let sim_rng = ChaCha8Rng::seed_from_u64(mix(seed, SALT_LOG, log_index as u64));
    let mut ego_rng = ChaCha8Rng::seed_from_u64(mix(seed, SALT_EGO, log_index as u64));
    let mut sim = Sim::new(map, sim_rng);
    sim.target_vehicles = cfg.traffic.vehicles;
    sim.target_cyclists = cfg.traffic.cyclists;
    sim.speed_spread = cfg.traffic.speed_spread;
    sim.configure_events(&cfg.events);
    // Logs on one map start at different points of the signal cycles.
    sim.t = ego_rng.random_range(0.0..120.0);
    sim.populate();
    sim.place_pedestrians(cfg.traffic.pedestrians);
    sim.place_statics(cfg.traffic.parked_cars, cfg.traffic.static_objects);
    let warmup_steps = (cfg.warmup_s / DT).round() as usize;
    for _ in 0..warmup_steps {
        sim.step();
    }
    // A yellow-light start (a configured share of the logs, `events.yellow_light_share`): a yellow light that
    // the ego meets on its own is rare (1.6–3.1 % of the scenes of five 50-log worlds), so these logs try for
    // up to 40 s of simulated time (80 tries, 0.5 s apart) to find a place from which the ego reaches its first
    // signal as that light turns yellow, then place it as the other logs do (60 tries).
    let timed_yellow = ego_rng.random::<f64>() < cfg.events.yellow_light_share;
    let timed_tries = if timed_yellow { 80 } else { 0 };
    let mut placed = false;
    for k in 0..timed_tries + 60 {
        if place_ego(&mut sim, cfg, &mut ego_rng, k < timed_tries) {
            placed = true;
            break;
        }
        for _ in 0..5 {
            sim.step();
        }
    }
    if !placed {
        return Err(WorldError::NoEgoStart { log: log_index, map: map_name(seed, map_index) });
    }
    let lname = log_name(seed, log_index);
    let mname = map_name(seed, map_index);
    let steps = (cfg.log_duration_s / DT).round() as usize;
    let mut frames = Vec::new();
    let mut infos: Vec<FrameInfo> = Vec::new();
    for step in 0..=steps {
        if step % 5 == 0 {
            let (f, info) = record_frame(&sim, seed, log_index, frames.len(), cfg.agent_radius_m);
            frames.push(f);
            infos.push(info);
        }
        if step == steps {
            break;
        }
        let speed = sim.ego.as_ref().map_or(0.0, |e| e.state.speed);
        if sim.ego_route_left() < speed * DT * 5.0 + 1.0 {
            break;
        }
        sim.step();
    }
    let scenes = cut_scenes(&frames, &infos, &lname, &mname, cfg.stride, cfg.num_future_frames);
    Ok(GeneratedLog {
        log_name: lname,
        map_name: mname,
        map_index,
        frames: frames.len(),
        scenes,
        violations: sim.violations,
        events: sim.events.counts,
    })
}
