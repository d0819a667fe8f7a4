//! End-to-end tests of the world: safety of the expert over generated scenes, coverage of situations and
//! commands, determinism, splits.

use super::*;
use drivestack_scene::geom::segments_intersect;
use drivestack_scene::{DrivingCommand, Map, Point2, Scene, Situation, PACIFICA};
use std::sync::OnceLock;

/// Enough logs for well over 1,000 scenes, generated once for all tests of this module.
fn big_world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let cfg = WorldConfig::default();
        let mut logs = 12;
        loop {
            let w = generate_world(&cfg, 2024, logs, |_| {}).expect("generates");
            if w.scenes().count() >= 1000 {
                return w;
            }
            logs += 4;
        }
    })
}

/// Front bumper crossings of lane-connector entries whose light is red in both frames around the crossing.
fn red_entries(map: &Map, scene: &Scene) -> usize {
    let mut n = 0;
    let frames = &scene.frames;
    let cur = scene.current_index();
    for k in cur..frames.len() - 1 {
        let a = frames[k].ego.pose.advance(PACIFICA.front_length).position();
        let b = frames[k + 1].ego.pose.advance(PACIFICA.front_length).position();
        let later = frames[(k + 2).min(frames.len() - 1)].ego.pose.advance(PACIFICA.front_length).position();
        let mut crossed: Vec<(u64, bool)> = Vec::new();
        for c in &map.layers.lane_connectors {
            let pose = c.baseline.interpolate(0.0);
            let n = pose.direction().perp();
            let (l, r) = (pose.position() + n * 1.9, pose.position() - n * 1.9);
            if (b - a).dot(pose.direction()) > 0.0 && segments_intersect(a, b, l, r) {
                crossed.push((c.id, frames[k].is_red(c.id) && frames[k + 1].is_red(c.id)));
            }
        }
        // The connector the ego follows: the one whose baseline its front bumper is nearest to afterwards.
        let chosen = crossed.iter().min_by(|x, y| {
            let dx = map.connector(x.0).map_or(f64::INFINITY, |c| c.baseline.project(later).point.distance(later));
            let dy = map.connector(y.0).map_or(f64::INFINITY, |c| c.baseline.project(later).point.distance(later));
            dx.total_cmp(&dy)
        });
        if chosen.is_some_and(|c| c.1) {
            n += 1;
        }
    }
    n
}

#[test]
fn expert_future_is_drivable_collision_free_and_stops_for_red() {
    let w = big_world();
    let maps: Vec<Map> = w.maps.iter().map(|l| Map::new(l.clone())).collect();
    let mut scenes = 0;
    let (mut off, mut overlaps, mut red) = (0, 0, 0);
    for log in &w.logs {
        let map = &maps[log.map_index];
        for scene in &log.scenes {
            scenes += 1;
            for i in scene.current_index() + 1..scene.frames.len() {
                let fp = scene.ego_footprint(i);
                if !fp.corners().iter().all(|c| map.is_drivable(*c)) {
                    off += 1;
                }
                overlaps += scene.frames[i].agents.iter().filter(|a| a.oriented_box().intersects(&fp)).count();
            }
            red += red_entries(map, scene);
        }
    }
    let v = w.violations();
    eprintln!("{scenes} scenes in {} logs; counters {v:?}", w.logs.len());
    assert!(scenes >= 1000);
    assert_eq!(
        (off, overlaps, red),
        (0, 0, 0),
        "future poses off the drivable area / overlapping agents / red entries"
    );
    assert_eq!((v.ego_collisions, v.ego_off_drivable, v.ego_red_light_entries), (0, 0, 0), "{v:?}");
}

#[test]
fn every_situation_and_command_occurs() {
    let w = big_world();
    let st = summarize(w.scenes());
    eprintln!("{st}");
    for s in Situation::ALL {
        assert!(st.situations[&s] > 0, "no scene tagged {}", s.name());
    }
    for c in [DrivingCommand::Left, DrivingCommand::Straight, DrivingCommand::Right] {
        assert!(st.commands[&c] > 0, "no scene with command {}", c.name());
    }
    assert_eq!(st.speed_histogram.iter().sum::<usize>(), st.scenes);
    assert!(st.speed_histogram[5] > 0, "the ego drives at 10-12 m/s somewhere");
}

#[test]
fn scenes_are_cut_like_navsim() {
    let w = big_world();
    let log = &w.logs[0];
    let s = &log.scenes[0];
    assert_eq!((s.num_history_frames, s.num_future_frames, s.frames.len()), (4, 10, 14));
    // The trajectory is the first 8 future poses (4 s), not all 10.
    let t = s.future_trajectory();
    assert_eq!(t.poses.len(), 8);
    let origin = s.current_frame().ego.pose;
    assert_eq!(t.poses[7], origin.relative(s.frames[s.current_index() + 8].ego.pose));
    assert_eq!(s.cameras.len(), drivestack_scene::navsim_rig().len());
    assert_eq!(s.token, s.current_frame().token);
    for f in &s.frames {
        assert_eq!(f.token.len(), 16);
        assert!(f.token.chars().all(|c| c.is_ascii_hexdigit()));
        let ids: Vec<u64> = f.traffic_lights.iter().map(|l| l.lane_connector_id).collect();
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        assert_eq!(ids, sorted);
        assert!(!f.roadblock_ids.is_empty());
        for a in &f.agents {
            assert!(a.pose.position().distance(f.ego.pose.position()) <= 70.0 + 1e-9);
        }
    }
    for pair in s.frames.windows(2) {
        assert_eq!(pair[1].timestamp_us - pair[0].timestamp_us, 500_000);
    }
    // Stride 1: consecutive scenes are one frame apart.
    assert_eq!(log.scenes[1].frames[0].token, s.frames[1].token);
    // Tokens are unique over the world.
    let mut tokens: Vec<&str> = w.scenes().map(|s| s.token.as_str()).collect();
    let n = tokens.len();
    tokens.sort_unstable();
    tokens.dedup();
    assert_eq!(tokens.len(), n);
    // Track tokens are stable: an agent seen in two frames keeps its token and moves plausibly.
    let (f0, f1) = (&s.frames[0], &s.frames[1]);
    let mut matched = 0;
    for a in &f0.agents {
        if let Some(b) = f1.agents.iter().find(|b| b.track_token == a.track_token) {
            assert!(a.pose.position().distance(b.pose.position()) < 12.0);
            matched += 1;
        }
    }
    assert!(matched > 0);
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let cfg = WorldConfig { log_duration_s: 20.0, ..WorldConfig::default() };
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| generate_world(&cfg, seed, 3, |_| {}).expect("generates"))
    };
    let bytes = |w: &World| serde_json::to_vec(&w.logs).expect("serializes");
    let a = run(1, 5);
    let b = run(2, 5);
    assert_eq!(bytes(&a), bytes(&b));
    assert_eq!(a.maps, b.maps);
    assert_eq!(a.splits, b.splits);
    let c = run(2, 6);
    assert_ne!(bytes(&a), bytes(&c));
    // One log alone is the same log as inside the world.
    let single = generate_log(&cfg, 5, 2).expect("generates");
    assert_eq!(serde_json::to_vec(&single).expect("x"), serde_json::to_vec(&a.logs[2]).expect("x"));
}

#[test]
fn splits_cover_every_log_once() {
    let w = big_world();
    let s = &w.splits;
    assert!(!s.test.is_empty() && !s.val.is_empty());
    let mut all: Vec<&String> = s.train.iter().chain(&s.val).chain(&s.test).collect();
    assert_eq!(all.len(), w.logs.len());
    all.sort();
    all.dedup();
    assert_eq!(all.len(), w.logs.len());
    let n = w.logs.len() as f64;
    assert!((s.train.len() as f64) >= 0.7 * n, "{:?}", (s.train.len(), s.val.len(), s.test.len()));
}

#[test]
fn driving_command_follows_the_route_centreline() {
    use drivestack_scene::{Polyline, Pose2};
    let straight = Polyline::new((0..=40).map(|i| Point2::new(i as f64, 0.0)).collect());
    assert_eq!(scenes::driving_command(Some(&straight), Pose2::new(5.0, 0.0, 0.0)), DrivingCommand::Straight);
    assert_eq!(scenes::driving_command(Some(&straight), Pose2::new(25.0, 0.0, 0.0)), DrivingCommand::Unknown);
    assert_eq!(scenes::driving_command(None, Pose2::new(5.0, 0.0, 0.0)), DrivingCommand::Unknown);
    // A left turn: 10 m straight, then a quarter circle of radius 10 m to the left.
    let mut pts: Vec<Point2> = (0..=10).map(|i| Point2::new(i as f64, 0.0)).collect();
    for k in 1..=30 {
        let a = k as f64 / 30.0 * std::f64::consts::FRAC_PI_2;
        pts.push(Point2::new(10.0 + 10.0 * a.sin(), 10.0 - 10.0 * a.cos()));
    }
    pts.extend((1..=20).map(|i| Point2::new(20.0, 10.0 + i as f64)));
    let left = Polyline::new(pts.clone());
    assert_eq!(scenes::driving_command(Some(&left), Pose2::new(0.0, 0.0, 0.0)), DrivingCommand::Left);
    let right = Polyline::new(pts.iter().map(|p| Point2::new(p.x, -p.y)).collect());
    assert_eq!(scenes::driving_command(Some(&right), Pose2::new(0.0, 0.0, 0.0)), DrivingCommand::Right);
}

#[test]
fn summary_counts_what_it_sees() {
    let w = big_world();
    let st = summarize(w.logs[0].scenes.iter());
    assert_eq!(st.scenes, w.logs[0].scenes.len());
    assert_eq!(st.commands.values().sum::<usize>(), st.scenes);
    let stopped = w.logs[0].scenes.iter().filter(|s| s.current_frame().ego.velocity.norm() < 0.2).count();
    assert_eq!(st.situations[&Situation::Stopped], stopped);
    let text = st.to_string();
    assert!(text.contains("pedestrian_crossing") && text.contains("straight"));
}

/// Diagnostics (run with `--ignored --nocapture`): per-log frames, longest stop and counters.
#[test]
#[ignore]
fn print_log_diagnostics() {
    let w = big_world();
    for log in &w.logs {
        let mut frames: Vec<&drivestack_scene::Frame> = Vec::new();
        for s in &log.scenes {
            if frames.is_empty() {
                frames.extend(s.frames.iter());
            } else {
                frames.push(s.frames.last().expect("frames"));
            }
        }
        let mut longest = 0;
        let mut run = 0;
        for f in &frames {
            if f.ego.velocity.norm() < 0.2 {
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
        }
        let st = summarize(log.scenes.iter());
        eprintln!(
            "{} frames {} scenes {} longest stop {:.1}s cmds {:?} sit {:?} {:?}",
            log.log_name,
            log.frames,
            log.scenes.len(),
            longest as f64 * 0.5,
            st.commands.values().collect::<Vec<_>>(),
            st.situations.values().collect::<Vec<_>>(),
            log.violations
        );
    }
    eprintln!("{}", summarize(w.scenes()));
}

#[test]
fn expert_drives_comfortably() {
    let w = big_world();
    let (mut n, mut hard, mut max_a, mut max_dh, mut max_v) = (0usize, 0usize, 0.0f64, 0.0f64, 0.0f64);
    for s in w.scenes() {
        let f = s.current_frame();
        let a = f.ego.acceleration.x;
        n += 1;
        if a.abs() > 3.0 + 1e-9 {
            hard += 1;
        }
        max_a = max_a.max(a.abs());
        max_v = max_v.max(f.ego.velocity.x);
        let next = &s.frames[s.current_index() + 1];
        let dh = drivestack_scene::geom::normalize_angle(next.ego.pose.heading - f.ego.pose.heading).abs();
        max_dh = max_dh.max(dh);
    }
    eprintln!(
        "{n} frames: {hard} with |a| > 3, max |a| {max_a:.2}, max heading step {max_dh:.3} rad, max v {max_v:.1}"
    );
    assert!(hard * 100 <= n, "more than 1% of frames brake or accelerate harder than 3 m/s²");
    // The staged situations (a vehicle swerving in beside the ego, a pedestrian stepping out) make the
    // expert's last-resort guard stop it within one step now and then: 1 frame of 1,296 measured (seed
    // 2024). Those stay rare; every other frame keeps to the 8 m/s² emergency limit.
    let beyond = w.scenes().filter(|s| s.current_frame().ego.acceleration.x.abs() > 8.0 + 1e-9).count();
    assert!(beyond * 500 <= n, "{beyond} of {n} frames beyond 8 m/s² (max {max_a:.1})");
    assert!(max_v <= 15.6 + 1e-9, "speed limits hold");
    assert!(max_dh < 0.8, "heading changes at most 0.8 rad in 0.5 s");
}

/// The speed target of the issue: 1,000 scenes in under 30 s on 2 cores. Meaningful in release only:
/// `cargo test --release -p drivestack-world -- --ignored generation_speed --nocapture`.
#[test]
#[ignore]
fn generation_speed() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
    let cfg = WorldConfig::default();
    let start = std::time::Instant::now();
    let w = pool.install(|| generate_world(&cfg, 77, 11, |_| {}).expect("generates"));
    let secs = start.elapsed().as_secs_f64();
    let n = w.scenes().count();
    eprintln!("{n} scenes in {secs:.2} s ({:.0} scenes/s)", n as f64 / secs);
    assert!(n >= 1000);
    assert!(secs < 30.0);
}

#[test]
fn eight_future_frames_and_the_rule_based_expert_remain_available() {
    let cfg = WorldConfig {
        log_duration_s: 20.0,
        num_future_frames: 8,
        expert: ExpertKind::RuleBased,
        ..WorldConfig::default()
    };
    let rule = generate_log(&cfg, 11, 0).expect("generates");
    let s = &rule.scenes[0];
    assert_eq!((s.num_future_frames, s.frames.len()), (8, 12));
    assert_eq!(s.future_trajectory().poses.len(), 8);
    // Same seed, same frames, but 10-frame windows: two scenes fewer per log, same current frames.
    let long = generate_log(&WorldConfig { num_future_frames: 10, ..cfg.clone() }, 11, 0).expect("generates");
    assert_eq!(long.frames, rule.frames);
    assert_eq!(long.scenes.len() + 2, rule.scenes.len());
    assert_eq!(long.scenes[0].frames[..12], rule.scenes[0].frames[..]);
    // The expert drives the log: PDM-Closed moves the ego differently from the rule-based expert.
    let pdm = generate_log(&WorldConfig { expert: ExpertKind::PdmClosed, ..cfg }, 11, 0).expect("generates");
    let ego = |l: &GeneratedLog| l.scenes.iter().map(|s| s.current_frame().ego.pose).collect::<Vec<_>>();
    assert_ne!(ego(&pdm), ego(&rule));
    assert_eq!(pdm.violations, Violations::default(), "{:?}", pdm.violations);
    assert_eq!(rule.violations, Violations::default(), "{:?}", rule.violations);
}

/// Diagnostics of the staged situations (run with `--ignored --nocapture`): events per log, stopped share
/// and the tags of the stopped scenes.
#[test]
#[ignore]
fn print_event_diagnostics() {
    let cfg = WorldConfig::default();
    let w = generate_world(&cfg, 1, 8, |_| {}).expect("generates");
    let mut ev = crate::EventCounts::default();
    for log in &w.logs {
        ev.add(&log.events);
        let stopped = log.scenes.iter().filter(|s| s.situations.contains(&Situation::Stopped)).count();
        eprintln!("{} scenes {} stopped {} events {:?}", log.log_name, log.scenes.len(), stopped, log.events);
    }
    let mut why: std::collections::BTreeMap<String, usize> = Default::default();
    for s in w.scenes().filter(|s| s.situations.contains(&Situation::Stopped)) {
        let key: Vec<&str> = s.situations.iter().filter(|x| **x != Situation::Stopped).map(|x| x.name()).collect();
        *why.entry(key.join("+")).or_default() += 1;
    }
    eprintln!("events {ev:?}\nstopped scenes by tags: {why:#?}");
    eprintln!("{}", summarize(w.scenes()));
}

/// A small world with the navtest-style filter applied to val and test.
fn filtered_world() -> &'static (World, World, WorldConfig) {
    static W: OnceLock<(World, World, WorldConfig)> = OnceLock::new();
    W.get_or_init(|| {
        let cfg = WorldConfig { log_duration_s: 40.0, ..WorldConfig::default() };
        let raw = generate_world(&cfg, 31, 10, |_| {}).expect("generates");
        let mut filtered = raw.clone();
        apply_filter(&mut filtered, &cfg, 31);
        (raw, filtered, cfg)
    })
}

#[test]
fn the_filter_keeps_only_scenes_constant_velocity_fails_with_clean_labels() {
    use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
    let (raw, w, cfg) = filtered_world();
    let report = w.filter.as_ref().expect("the report is recorded");
    assert_eq!(report.settings, cfg.filter);
    assert!(!report.splits.contains_key("train"), "train is not filtered by default");
    let maps: Vec<Map> = w.maps.iter().map(|l| Map::new(l.clone())).collect();
    for (split, names) in [("val", &w.splits.val), ("test", &w.splits.test)] {
        let c = &report.splits[split];
        let before: usize = raw.logs.iter().filter(|l| names.contains(&l.log_name)).map(|l| l.scenes.len()).sum();
        let kept: Vec<&Scene> =
            w.logs.iter().filter(|l| names.contains(&l.log_name)).flat_map(|l| l.scenes.iter()).collect();
        assert_eq!(c.before, before);
        assert_eq!(c.kept, kept.len());
        assert_eq!(
            c.before,
            c.kept + c.dropped_constant_velocity + c.dropped_label_error + c.dropped_stationary + c.dropped_unscorable
        );
        assert!(c.kept > 0 && c.kept < c.before, "{split}: {c:?}");
        let stationary = kept.iter().filter(|s| s.current_frame().ego.velocity.norm() < 0.2).count();
        assert!(stationary as f64 <= cfg.filter.stationary_share * c.kept as f64 + 1e-9, "{stationary} of {}", c.kept);
        for s in kept {
            let log = w.logs.iter().find(|l| l.log_name == s.log_name).expect("log");
            let cache = MetricCache::from_scene(s, &maps[log.map_index]).expect("cache");
            let p = PreparedCache::new(&cache).expect("prepared");
            let v = s.current_frame().ego.velocity.norm();
            let cv: Vec<[f64; 3]> = (1..=8).map(|k| [v * 0.5 * k as f64, 0.0, 0.0]).collect();
            assert_eq!(cfg.filter.metric, FilterMetric::Epdms, "the default judges by EPDMS");
            assert!(
                p.score_v2(&cv, V2Options::default()).expect("scores").epdms < cfg.filter.cv_pdms_max,
                "{}",
                s.token
            );
            let e = p.score_v2(&cache.trajectory, V2Options { human_filter: false }).expect("scores").raw;
            assert_eq!((e.nc, e.dac, e.ddc, e.tlc), (1.0, 1.0, 1.0, 1.0), "{}", s.token);
        }
    }
    // Train keeps every scene; the same world, config and seed keep the same scenes.
    let train = |w: &World| {
        w.logs.iter().filter(|l| w.splits.train.contains(&l.log_name)).map(|l| l.scenes.len()).sum::<usize>()
    };
    assert_eq!(train(w), train(raw));
    let mut again = raw.clone();
    assert_eq!(apply_filter(&mut again, cfg, 31), *report);
    assert_eq!(again.logs, w.logs);
}

#[test]
fn the_filter_can_judge_constant_velocity_by_pdms() {
    use drivestack_pdm::{MetricCache, PreparedCache};
    let (raw, by_epdms, cfg) = filtered_world();
    let cfg = WorldConfig { filter: FilterConfig { metric: FilterMetric::Pdms, ..cfg.filter.clone() }, ..cfg.clone() };
    let mut w = raw.clone();
    let report = apply_filter(&mut w, &cfg, 31);
    assert_eq!(report.settings.metric, FilterMetric::Pdms);
    let maps: Vec<Map> = w.maps.iter().map(|l| Map::new(l.clone())).collect();
    let kept = |w: &World| -> Vec<String> {
        let names: Vec<&String> = w.splits.val.iter().chain(&w.splits.test).collect();
        w.logs
            .iter()
            .filter(|l| names.contains(&&l.log_name))
            .flat_map(|l| l.scenes.iter().map(|s| s.token.clone()))
            .collect()
    };
    assert_ne!(kept(&w), kept(by_epdms), "the two scores keep other scenes");
    for l in w.logs.iter().filter(|l| w.splits.test.contains(&l.log_name)) {
        for s in &l.scenes {
            let cache = MetricCache::from_scene(s, &maps[l.map_index]).expect("cache");
            let p = PreparedCache::new(&cache).expect("prepared");
            let v = s.current_frame().ego.velocity.norm();
            let cv: Vec<[f64; 3]> = (1..=8).map(|k| [v * 0.5 * k as f64, 0.0, 0.0]).collect();
            let e = p.score_v1(&cv).expect("scores").pdms;
            assert!(e < cfg.filter.cv_pdms_max, "{}: constant velocity PDMS {e}", s.token);
        }
    }
}

#[test]
fn the_filter_can_be_widened_to_train_and_switched_off() {
    let (raw, _, cfg) = filtered_world();
    let all = WorldConfig {
        filter: FilterConfig { train: true, val: false, test: false, ..cfg.filter.clone() },
        ..cfg.clone()
    };
    let mut w = raw.clone();
    let r = apply_filter(&mut w, &all, 31);
    assert_eq!(r.splits.keys().collect::<Vec<_>>(), ["train"]);
    let test = |w: &World| {
        w.logs.iter().filter(|l| w.splits.test.contains(&l.log_name)).map(|l| l.scenes.len()).sum::<usize>()
    };
    assert_eq!(test(&w), test(raw));
    assert!(r.splits["train"].kept < r.splits["train"].before);
    let none = WorldConfig {
        filter: FilterConfig { train: false, val: false, test: false, ..cfg.filter.clone() },
        ..cfg.clone()
    };
    let mut w = raw.clone();
    assert!(apply_filter(&mut w, &none, 31).splits.is_empty());
    assert_eq!(w.logs, raw.logs);
}

#[test]
fn staged_events_happen_and_their_situations_are_tagged() {
    let w = big_world();
    let mut ev = EventCounts::default();
    for l in &w.logs {
        ev.add(&l.events);
    }
    eprintln!("{ev:?}");
    assert!(ev.blocked_lane > 0 && ev.lead_braking > 0 && ev.pedestrian_step_out > 0, "{ev:?}");
    assert!(ev.cyclist + ev.cut_in > 0, "{ev:?}");
    let st = summarize(w.scenes());
    for s in Situation::PERCEPTION {
        assert!(st.situations[&s] > 0, "no scene tagged {}", s.name());
    }
    // No staged event at all when every rate is zero.
    let off = WorldConfig {
        log_duration_s: 20.0,
        events: EventConfig {
            blocked_lane_per_min: 0.0,
            cyclist_per_min: 0.0,
            lead_braking_per_min: 0.0,
            cut_in_per_min: 0.0,
            pedestrian_step_out_per_min: 0.0,
            ..EventConfig::default()
        },
        ..WorldConfig::default()
    };
    let log = generate_log(&off, 9, 0).expect("generates");
    assert_eq!(log.events, EventCounts::default());
}

/// Ten logs of ten scenes: log 3 has four cut-in scenes, log 5 eight, log 6 four yellow-light scenes, the
/// others none of the perception situations.
fn rare_logs() -> Vec<GeneratedLog> {
    (0..10)
        .map(|i| {
            let scenes = (0..10)
                .map(|k| Scene {
                    token: format!("{i}-{k}"),
                    log_name: format!("log{i}"),
                    map_name: "map".into(),
                    num_history_frames: 4,
                    num_future_frames: 10,
                    frames: Vec::new(),
                    cameras: Vec::new(),
                    situations: match i {
                        3 if k < 4 => vec![Situation::CutIn],
                        5 if k < 8 => vec![Situation::CutIn],
                        6 if k < 4 => vec![Situation::YellowLight],
                        _ => vec![Situation::Following],
                    },
                })
                .collect();
            GeneratedLog {
                log_name: format!("log{i}"),
                map_name: "map".into(),
                map_index: 0,
                frames: 10,
                scenes,
                violations: Violations::default(),
                events: EventCounts::default(),
            }
        })
        .collect()
}

#[test]
fn the_stratified_test_split_takes_the_logs_that_hold_the_rare_situations() {
    let logs = rare_logs();
    let mut cfg = WorldConfig::default();
    cfg.split.stratify = 0.1;
    // Two test logs. Each share counts up to 0.1, so one cut-in log (3 or 5) brings cut-ins to the cap and the
    // yellow log 6 is the only pick that raises the sum further. Without the cap log 5 (a cut-in share of 0.8)
    // would go first and log 3 tie with log 6 for the second pick.
    for seed in [1, 2, 3, 4, 5] {
        let s = split_logs(&cfg, seed, &logs);
        assert_eq!(s.test.len(), 2, "seed {seed}");
        assert!(s.test.contains(&"log6".to_string()), "seed {seed}: {:?}", s.test);
        assert!(s.test.contains(&"log3".to_string()) ^ s.test.contains(&"log5".to_string()), "{:?}", s.test);
        assert_eq!((s.val.len(), s.train.len()), (1, 7));
    }
    // Without it, the seeded shuffle alone: for this seed its first two logs are not a cut-in and the yellow log.
    cfg.split.stratify = 0.0;
    let plain = split_logs(&cfg, 1, &logs);
    assert_eq!(plain.test.len(), 2);
    assert!(!plain.test.contains(&"log6".to_string()) || !plain.test.iter().any(|l| l == "log3" || l == "log5"));
    // A negative share is refused by name.
    cfg.split.stratify = -0.1;
    assert!(cfg.validate().expect_err("refused").to_string().contains("split.stratify"));
}

/// The two free-driving kinematics helpers (the left-turn gap's time to cover a distance, the timed yellow
/// start's distance covered in a time) invert each other, on the ramp, past it and from a start faster than
/// the cap.
#[test]
fn time_to_cover_and_distance_in_invert_each_other() {
    use crate::motion::{distance_in, time_to_cover};
    for (v, a, cap) in [(0.0, 1.5, 8.3), (7.0, 1.0, 14.8), (12.0, 1.0, 10.0)] {
        for t in [0.5, 2.0, 5.0, 9.0, 20.0] {
            let d = distance_in(t, v, a, cap);
            assert!((time_to_cover(d, v, a, cap) - t).abs() < 1e-9, "v {v} a {a} cap {cap}: t {t}, d {d}");
        }
    }
    // From a stop at 1.5 m/s² up to 8.3 m/s: 12 m on the ramp in 4 s, then 8.3 m/s.
    assert!((distance_in(4.0, 0.0, 1.5, 8.3) - 12.0).abs() < 1e-9);
    assert!((distance_in(10.0, 0.0, 1.5, 8.3) - (8.3 * 8.3 / 3.0 + 8.3 * (10.0 - 8.3 / 1.5))).abs() < 1e-9);
}
