//! Property tests of the generator over many seeds.

use super::*;
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::map::{LaneLike, TurnType};
use drivestack_scene::{Point2, PACIFICA};
use rand::SeedableRng;
use std::collections::BTreeSet;

const SEEDS: u64 = 24;

fn gen(seed: u64) -> GeneratedMap {
    gen_with(&MapConfig::default(), seed)
}

fn gen_with(cfg: &MapConfig, seed: u64) -> GeneratedMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    generate_map(cfg, &format!("synthetic-{seed}"), &mut rng).expect("valid config")
}

fn heading(a: Point2, b: Point2) -> f64 {
    (b - a).angle()
}

/// Configs that stress the geometry: narrow and wide lanes, many lanes, all T junctions.
fn configs() -> Vec<MapConfig> {
    vec![
        MapConfig::default(),
        MapConfig { lane_width: 3.0, t_junction_probability: 1.0, ..MapConfig::default() },
        MapConfig { lane_width: 4.0, arterial_lanes: [3, 3], cross_lanes: [2, 2], ..MapConfig::default() },
        MapConfig { arterial_lanes: [1, 1], cross_lanes: [1, 1], t_junction_probability: 0.5, ..MapConfig::default() },
    ]
}

#[test]
fn ids_are_unique_and_links_are_consistent() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        let ids = map.all_ids();
        let set: BTreeSet<MapId> = ids.iter().copied().collect();
        assert_eq!(set.len(), ids.len(), "seed {seed}: duplicate ids");
        let l = &g.layers;
        assert!((2..=4).contains(&l.intersections.len()));
        for lane in &l.lanes {
            let rb = map.roadblock(lane.roadblock_id).expect("lane's roadblock");
            assert_eq!(rb.lane_ids[lane.index as usize], lane.id);
            for &c in &lane.outgoing_connectors {
                assert_eq!(map.connector(c).expect("connector").from_lane, lane.id);
            }
            for &c in &lane.incoming_connectors {
                assert_eq!(map.connector(c).expect("connector").to_lane, lane.id);
            }
            if let Some(n) = lane.left_neighbor {
                let n = map.lane(n).expect("neighbour");
                assert_eq!(
                    (n.roadblock_id, n.index + 1, n.right_neighbor),
                    (lane.roadblock_id, lane.index, Some(lane.id))
                );
            }
            for b in [lane.left_boundary_id, lane.right_boundary_id] {
                assert!(l.boundaries.iter().any(|x| x.id == b));
            }
            let spacing = lane.baseline.points().windows(2).map(|w| w[0].distance(w[1])).fold(0.0, f64::max);
            assert!(spacing <= 1.0 + 1e-9, "vertex spacing {spacing}");
        }
        for c in &l.lane_connectors {
            let rbc = map.roadblock_connector(c.roadblock_connector_id).expect("rbc");
            assert!(rbc.lane_connector_ids.contains(&c.id));
            assert_eq!(map.lane(c.from_lane).expect("from").roadblock_id, rbc.from_roadblock);
            assert_eq!(map.lane(c.to_lane).expect("to").roadblock_id, rbc.to_roadblock);
            assert!(map.roadblock(rbc.from_roadblock).expect("rb").outgoing.contains(&rbc.id));
            assert!(map.roadblock(rbc.to_roadblock).expect("rb").incoming.contains(&rbc.id));
            assert_eq!(c.stop_line_ids.len(), 1);
            let sl = l.stop_lines.iter().find(|s| s.id == c.stop_line_ids[0]).expect("stop line");
            assert!(sl.lane_connector_ids.contains(&c.id));
            assert!(l.intersections.iter().any(|i| Some(i.id) == c.intersection_id));
            assert!(g.priority(c.id).is_some());
        }
        // One roadblock connector per (from, to) pair.
        let pairs: BTreeSet<(MapId, MapId)> =
            l.roadblock_connectors.iter().map(|r| (r.from_roadblock, r.to_roadblock)).collect();
        assert_eq!(pairs.len(), l.roadblock_connectors.len());
    }
}

#[test]
fn turn_rules_hold() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        for c in &g.layers.lane_connectors {
            let (from, to) = (map.lane(c.from_lane).expect("from"), map.lane(c.to_lane).expect("to"));
            let n_from = map.roadblock(from.roadblock_id).expect("rb").lane_ids.len() as u32;
            let n_to = map.roadblock(to.roadblock_id).expect("rb").lane_ids.len() as u32;
            match c.turn {
                TurnType::Left => assert_eq!((from.index, to.index), (0, 0)),
                TurnType::Right => assert_eq!((from.index, to.index), (n_from - 1, n_to - 1)),
                TurnType::Straight => assert_eq!(from.index, to.index),
            }
            let dh = normalize_angle(
                heading(c.baseline.points()[c.baseline.len() - 2], c.baseline.last().expect("end"))
                    - heading(c.baseline.points()[0], c.baseline.points()[1]),
            );
            let want = match c.turn {
                TurnType::Straight => 0.0,
                TurnType::Left => std::f64::consts::FRAC_PI_2,
                TurnType::Right => -std::f64::consts::FRAC_PI_2,
            };
            assert!((dh - want).abs() < 0.15, "seed {seed}: {:?} turns {dh}", c.turn);
        }
    }
}

#[test]
fn connectors_join_their_lanes_with_continuous_heading() {
    for cfg in configs() {
        for seed in 0..SEEDS {
            let g = gen_with(&cfg, seed);
            let map = g.to_map();
            for c in &g.layers.lane_connectors {
                let from = &map.lane(c.from_lane).expect("from").baseline;
                let to = &map.lane(c.to_lane).expect("to").baseline;
                let b = c.baseline.points();
                assert!(b[0].distance(from.last().expect("pt")) < 1e-6);
                assert!(b[b.len() - 1].distance(to.first().expect("pt")) < 1e-6);
                let f = from.points();
                let t = to.points();
                let jump_in = normalize_angle(heading(b[0], b[1]) - heading(f[f.len() - 2], f[f.len() - 1]));
                let jump_out = normalize_angle(heading(t[0], t[1]) - heading(b[b.len() - 2], b[b.len() - 1]));
                // A 1 m chord of the tightest turn (radius ≥ 9.5 m) deviates ≤ 0.053 rad from the tangent.
                assert!(jump_in.abs() < 0.06 && jump_out.abs() < 0.06, "seed {seed}: {jump_in} {jump_out}");
                for w in b.windows(3) {
                    let d = normalize_angle(heading(w[1], w[2]) - heading(w[0], w[1]));
                    assert!(d.abs() < 0.12, "kink {d}");
                }
            }
        }
    }
}

#[test]
fn baselines_and_pacifica_footprints_stay_drivable() {
    for (k, cfg) in configs().into_iter().enumerate() {
        // All seeds for the defaults, half of them for the stress configs (the test is the slowest one).
        for seed in 0..if k == 0 { SEEDS } else { SEEDS / 2 } {
            let g = gen_with(&cfg, seed);
            let map = g.to_map();
            let items: Vec<LaneLike<'_>> = g
                .layers
                .lanes
                .iter()
                .map(LaneLike::Lane)
                .chain(g.layers.lane_connectors.iter().map(LaneLike::Connector))
                .collect();
            for item in items {
                let base = item.baseline();
                for p in base.points() {
                    assert!(map.is_drivable(*p), "seed {seed}: baseline point {p:?} of {} not drivable", item.id());
                }
                // Dead ends have a run-out, so the whole body fits from the first to the last baseline point.
                let step = if matches!(item, LaneLike::Lane(_)) { 1.0 } else { 0.5 };
                let n = (base.length() / step).ceil() as usize;
                for k in 0..=n {
                    let s = base.length() * k as f64 / n as f64;
                    let fp = PACIFICA.footprint(base.interpolate(s));
                    for corner in fp.corners() {
                        assert!(
                            map.is_drivable(corner),
                            "seed {seed} cfg w={}: corner {corner:?} of {} at s={s:.1} not drivable",
                            cfg.lane_width,
                            item.id()
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn lane_polygons_of_a_roadblock_do_not_overlap() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        let w = MapConfig::default().lane_width;
        for rb in &g.layers.roadblocks {
            let lanes: Vec<_> = rb.lane_ids.iter().map(|&id| map.lane(id).expect("lane")).collect();
            for a in &lanes {
                // Points 0.05 m inside each side of lane a must not lie in another lane of the roadblock.
                let probes: Vec<Point2> = [w / 2.0 - 0.05, 0.0, -(w / 2.0 - 0.05)]
                    .iter()
                    .flat_map(|&d| a.baseline.offset(d).points().to_vec())
                    .collect();
                for b in &lanes {
                    if a.id == b.id {
                        continue;
                    }
                    assert!(probes.iter().all(|p| !b.polygon.contains(*p)), "seed {seed}: lanes {} {}", a.id, b.id);
                    assert!(a.polygon.exterior.iter().all(|p| !b.polygon.contains(*p)));
                }
                assert!(rb.polygon.contains(a.baseline.points()[a.baseline.len() / 2]));
            }
        }
    }
}

#[test]
fn conflicting_connectors_of_different_phases_are_never_green_together() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        assert_eq!(g.signals.len(), g.layers.intersections.len());
        for plan in &g.signals {
            let all: Vec<MapId> = plan.phases.iter().flat_map(|p| p.green_connectors.clone()).collect();
            let set: BTreeSet<MapId> = all.iter().copied().collect();
            assert_eq!(set.len(), all.len(), "a connector in two phases");
            // Phase 0 is the arterial's, with its longer green.
            assert!((25.0..=40.0).contains(&plan.phases[0].green_s), "{:?}", plan.phases[0]);
            for p in &plan.phases[1..] {
                assert!((12.0..=25.0).contains(&p.green_s));
            }
        }
        for c in &g.layers.lane_connectors {
            assert!(g.plan_of(c.id).is_some(), "every connector is signalised");
        }
        let mut cross_phase = 0;
        for conf in &g.conflicts {
            let plan = g.plan_of(conf.a).expect("plan");
            let (pa, pb) = (plan.phase_of(conf.a), plan.phase_of(conf.b));
            if pa == pb {
                continue;
            }
            cross_phase += 1;
            let mut t = -30.0;
            while t < 2.0 * plan.cycle_s() {
                let (sa, sb) = (g.light_state(conf.a, t), g.light_state(conf.b, t));
                assert!(sa == Some(LightState::Red) || sb == Some(LightState::Red), "seed {seed} t={t}");
                t += 0.25;
            }
        }
        assert!(cross_phase > 0, "arterial and cross movements do conflict");
    }
}

#[test]
fn conflicts_and_priorities_make_sense() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        for c in &g.layers.lane_connectors {
            let expected = if c.turn == TurnType::Left { 1 } else { 2 };
            assert_eq!(g.priority(c.id), Some(expected));
        }
        for conf in &g.conflicts {
            let (a, b) = (map.connector(conf.a).expect("a"), map.connector(conf.b).expect("b"));
            assert_ne!(a.from_lane, b.from_lane);
            assert_eq!(conf.merge, a.to_lane == b.to_lane);
            assert!(a.polygon.intersects(&b.polygon));
        }
        // Straight neighbours side by side are not conflicts.
        for a in g.layers.lane_connectors.iter().filter(|c| c.turn == TurnType::Straight) {
            for b in g.layers.lane_connectors.iter().filter(|c| c.turn == TurnType::Straight) {
                if a.roadblock_connector_id == b.roadblock_connector_id && a.id != b.id {
                    assert!(g.conflicts_of(a.id).all(|c| c.a != b.id && c.b != b.id));
                }
            }
        }
        // Every arterial left turn crosses an opposing straight of its own (permissive) phase.
        for c in g.layers.lane_connectors.iter().filter(|c| c.turn == TurnType::Left) {
            let plan = g.plan_of(c.id).expect("plan");
            if plan.phase_of(c.id) != Some(0) {
                continue;
            }
            let crosses_straight = g.conflicts_of(c.id).any(|k| {
                let other = if k.a == c.id { k.b } else { k.a };
                map.connector(other).is_some_and(|o| o.turn == TurnType::Straight) && plan.phase_of(other) == Some(0)
            });
            assert!(crosses_straight, "seed {seed}: left {} yields to nothing", c.id);
        }
        // Connectors from different lanes into the same lane are recorded as merges.
        assert!(g.conflicts.iter().all(|c| c.a < c.b));
        let lcs = &g.layers.lane_connectors;
        for a in lcs {
            for b in lcs.iter().filter(|b| b.id > a.id && b.to_lane == a.to_lane && b.from_lane != a.from_lane) {
                assert!(g.conflicts.iter().any(|c| (c.a, c.b, c.merge) == (a.id, b.id, true)), "seed {seed}");
            }
        }
    }
}

#[test]
fn walkers_cross_the_red_arms_from_sidewalk_to_sidewalk() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        assert_eq!(g.crossings.len(), g.layers.crosswalks.len());
        let on_walkway = |p: Point2| g.layers.walkways.iter().any(|w| w.polygon.contains(p));
        for cr in &g.crossings {
            let cw = g.layers.crosswalks.iter().find(|c| c.id == cr.crosswalk_id).expect("crosswalk");
            let (a, b) = (cr.path.first().expect("start"), cr.path.last().expect("end"));
            assert!(on_walkway(a) && on_walkway(b), "seed {seed}: crossing {} ends off the sidewalk", cr.crosswalk_id);
            assert!(cw.polygon.contains(cr.path.interpolate(cr.path.length() / 2.0).position()));
            assert!(map.intersection_at(cw.polygon.centroid()) == Some(cr.intersection_id));
            assert!(!cr.connectors.is_empty());
            // Both ends are vertices of some sidewalk path.
            for end in [a, b] {
                assert!(g.sidewalk_paths.iter().any(|p| p.points().iter().any(|q| q.distance(end) < 1e-9)));
            }
            // Walk only while the crossed connectors' traffic is red (right turns excepted: they yield).
            let plan = g.signals.iter().find(|p| p.intersection_id == cr.intersection_id).expect("plan");
            let mut t = 0.0;
            let mut walked = false;
            while t < plan.cycle_s() {
                if g.walk_allowed(cr.crosswalk_id, t) {
                    walked = true;
                    for &c in &cr.connectors {
                        let conn = map.connector(c).expect("connector");
                        if conn.turn == TurnType::Straight {
                            assert_eq!(g.light_state(c, t), Some(LightState::Red), "seed {seed}");
                        }
                    }
                }
                t += 0.5;
            }
            assert!(walked, "every crosswalk gets a walk phase");
        }
        for p in &g.sidewalk_paths {
            for q in p.points() {
                assert!(!map.is_drivable(*q) || map.intersection_at(*q).is_none(), "sidewalk in a junction");
            }
        }
    }
}

#[test]
fn shoulder_and_parking_spots_are_where_they_should_be() {
    let mut carparks = 0;
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        assert!(g.shoulder_spots.len() > 20);
        let paths: Vec<&Polyline> = g
            .layers
            .lanes
            .iter()
            .map(|l| &l.baseline)
            .chain(g.layers.lane_connectors.iter().map(|c| &c.baseline))
            .collect();
        for s in &g.shoulder_spots {
            assert!(!map.is_drivable(s.position()), "seed {seed}: shoulder spot on the road");
            let clearance =
                paths.iter().map(|p| p.project(s.position()).point.distance(s.position())).fold(f64::MAX, f64::min);
            assert!(clearance > PACIFICA.width / 2.0 + 0.5, "seed {seed}: clearance {clearance}");
        }
        if let Some(cp) = g.layers.carpark_areas.first() {
            carparks += 1;
            assert!(g.parking_spots.len() >= 10);
            assert_eq!(g.layers.generic_drivable_areas.len(), 1);
            assert!(g.layers.generic_drivable_areas[0].polygon.intersects(&cp.polygon));
            for spot in &g.parking_spots {
                let b = drivestack_scene::OrientedBox::new(*spot, 5.2, 2.6);
                assert!(b.corners().iter().all(|c| cp.polygon.contains(*c)));
            }
            assert!(g.shoulder_spots.iter().all(|s| !cp.polygon.contains(s.position())));
        } else {
            assert!(g.parking_spots.is_empty());
        }
    }
    assert!(carparks > 3 && carparks < SEEDS as usize - 3, "carparks in about half the maps: {carparks}");
}

#[test]
fn variety_curves_and_t_junctions_appear() {
    let (mut curved, mut t_junctions, mut four_way) = (0, 0, 0);
    let mut lanes_seen = BTreeSet::new();
    for seed in 0..SEEDS {
        let g = gen(seed);
        let bends = g.layers.lanes.iter().any(|l| {
            let p = l.baseline.points();
            normalize_angle(heading(p[p.len() - 2], p[p.len() - 1]) - heading(p[0], p[1])).abs() > 0.15
        });
        curved += bends as usize;
        for i in &g.layers.intersections {
            let arms = g.layers.stop_lines.iter().filter(|s| {
                g.layers
                    .lane_connectors
                    .iter()
                    .any(|c| c.intersection_id == Some(i.id) && s.lane_connector_ids.contains(&c.id))
            });
            let rbs: BTreeSet<MapId> = arms
                .flat_map(|s| s.lane_connector_ids.iter())
                .filter_map(|c| g.layers.lane_connectors.iter().find(|x| x.id == *c))
                .filter_map(|c| g.layers.lanes.iter().find(|l| l.id == c.from_lane).map(|l| l.roadblock_id))
                .collect();
            match rbs.len() {
                3 => t_junctions += 1,
                4 => four_way += 1,
                n => panic!("{n} approaches"),
            }
        }
        lanes_seen.extend(g.layers.roadblocks.iter().map(|r| r.lane_ids.len()));
    }
    assert!(curved > SEEDS as usize / 3, "curved maps: {curved}");
    assert!(t_junctions > 3 && four_way > 10, "{t_junctions} T, {four_way} 4-way");
    assert_eq!(lanes_seen, BTreeSet::from([1, 2, 3]));
}

#[test]
fn routes_run_through_the_lane_and_roadblock_graphs() {
    for seed in 0..SEEDS {
        let g = gen(seed);
        let map = g.to_map();
        let l = &g.layers;
        let starts: Vec<&drivestack_scene::map::Roadblock> =
            l.roadblocks.iter().filter(|r| r.incoming.is_empty()).collect();
        let exits: Vec<MapId> = l.roadblocks.iter().filter(|r| r.outgoing.is_empty()).map(|r| r.id).collect();
        assert_eq!(starts.len(), exits.len(), "every dead end has an entry and an exit");
        for start in &starts {
            let mut reached = 0;
            for &exit in &exits {
                let Some(route) = roadblock_route(l, start.id, exit) else { continue };
                reached += 1;
                for w in route.windows(2) {
                    let ok = match (map.roadblock(w[0]), map.roadblock_connector(w[0])) {
                        (Some(r), _) => r.outgoing.contains(&w[1]),
                        (_, Some(c)) => c.to_roadblock == w[1],
                        _ => false,
                    };
                    assert!(ok, "broken link {} → {}", w[0], w[1]);
                }
                // The same trip at lane level, from a lane that can take the route's first connector.
                if route.len() > 1 {
                    let rbc = map.roadblock_connector(route[1]).expect("rbc");
                    let from_lane = map.connector(rbc.lane_connector_ids[0]).expect("connector").from_lane;
                    let to_lane = map.roadblock(exit).expect("exit").lane_ids[0];
                    if let Some(lr) = shortest_route(l, from_lane, to_lane) {
                        assert!(route_length(l, &lr) > 0.0);
                        for w in lr.windows(2) {
                            let ok = match (map.lane(w[0]), map.connector(w[0])) {
                                (Some(a), _) => a.outgoing_connectors.contains(&w[1]),
                                (_, Some(c)) => c.to_lane == w[1],
                                _ => false,
                            };
                            assert!(ok);
                        }
                    }
                }
            }
            // Every exit but the one behind the entry (no U-turns) is reachable.
            assert_eq!(reached, exits.len() - 1, "seed {seed}: from {}", start.id);
        }
    }
}

#[test]
fn same_seed_same_bytes() {
    for seed in [0, 7, 123] {
        let a = serde_json::to_vec(&gen(seed)).expect("serialize");
        let b = serde_json::to_vec(&gen(seed)).expect("serialize");
        assert_eq!(a, b);
        let back: GeneratedMap = serde_json::from_slice(&a).expect("deserialize");
        assert_eq!(serde_json::to_vec(&back).expect("serialize"), a);
    }
    assert_ne!(serde_json::to_vec(&gen(1)).expect("s"), serde_json::to_vec(&gen(2)).expect("s"));
}

#[test]
fn invalid_config_is_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let cfg = MapConfig { lane_width: -1.0, ..MapConfig::default() };
    assert!(generate_map(&cfg, "x", &mut rng).is_err());
}

/// Timing check (run with `--release -- --ignored`): prints the median generation time of one map.
#[test]
#[ignore = "timing; run in release"]
fn generation_time() {
    let cfg = MapConfig::default();
    let mut times: Vec<f64> = (0..40)
        .map(|seed| {
            let t = std::time::Instant::now();
            let g = gen_with(&cfg, seed);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            assert!(!g.layers.lanes.is_empty());
            dt
        })
        .collect();
    times.sort_by(f64::total_cmp);
    eprintln!("generate_map: median {:.2} ms, max {:.2} ms", times[20], times[39]);
}
