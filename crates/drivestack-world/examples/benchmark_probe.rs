//! Generates a world, applies the scene filter and scores the baselines on the filtered test split, in
//! memory: `cargo run --release -p drivestack-world --example benchmark_probe -- LOGS SEED`. Diagnostics, by
//! environment variable: `PROBE_SPLITS` (filter and score every split, not only test: more scenes, less noise),
//! `PROBE_V1` (the expert's v1 sub-scores and its comfort failures), `PROBE_LABELS` (filter off; the test scenes whose expert plan breaks a multiplier), `PROBE_ALL` (statistics of every simulated scene), `PROBE_ROWS` (the test scenes the
//! expert scores below 0.9 on), `PROBE_HARD` (scenes whose ego brakes or accelerates beyond 6 m/s², with the
//! history around it), `PROBE_ROUTES` (each log's route and the turns out of its first roadblock).

use drivestack_pdm::evaluate::{evaluate, BaselinePlanner, ScenePlanner, SceneSet};
use drivestack_pdm::V2Options;
use drivestack_scene::Map;
use drivestack_world::{apply_filter, generate_world, summarize, WorldConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let logs: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut cfg = WorldConfig::default();
    let every_split = std::env::var_os("PROBE_SPLITS").is_some();
    if every_split {
        cfg.filter.train = true;
    }
    let labels = std::env::var_os("PROBE_LABELS").is_some();
    if labels {
        cfg.filter.cv_pdms_max = 1.0;
        cfg.filter.drop_expert_label_errors = false;
        cfg.filter.stationary_share = 1.0;
    }
    let t = std::time::Instant::now();
    let mut world = generate_world(&cfg, seed, logs, |_| {}).expect("generates");
    let sim_s = t.elapsed().as_secs_f64();
    let mut ev = drivestack_world::EventCounts::default();
    for l in &world.logs {
        ev.add(&l.events);
    }
    if std::env::var_os("PROBE_ROUTES").is_some() {
        route_turns(&world);
    }
    if std::env::var_os("PROBE_ALL").is_some() {
        println!("ALL {}", summarize(world.scenes()));
    }
    let n_before = world.scenes().count();
    if std::env::var_os("PROBE_HARD").is_some() {
        for sc in world.scenes() {
            let f = sc.current_frame();
            if f.ego.acceleration.x.abs() > 6.0 {
                let sit: Vec<&str> = sc.situations.iter().map(|s| s.name()).collect();
                println!("hard {} a {:.1} v {:.1} {:?}", sc.token, f.ego.acceleration.x, f.ego.velocity.x, sit);
                for fr in &sc.frames[..=sc.current_index()] {
                    let near = nearby(fr, 15.0, 4.0);
                    let red: Vec<_> =
                        fr.traffic_lights.iter().map(|t| format!("{}:{:?}", t.lane_connector_id, t.state)).collect();
                    println!(
                        "   v {:.2} a {:.2} near {:?} lights {}",
                        fr.ego.velocity.x,
                        fr.ego.acceleration.x,
                        near,
                        red.len()
                    );
                }
            }
        }
    }
    for (i, l) in world.logs.iter().enumerate() {
        let v = &l.violations;
        if v.ego_collisions + v.ego_off_drivable + v.ego_red_light_entries + v.agent_collisions > 0 {
            println!("log {i} {} violations {v:?}", l.log_name);
            let map = Map::new(world.maps[l.map_index].clone());
            for sc in &l.scenes {
                let ci = sc.current_index();
                let fp = sc.ego_footprint(ci);
                let off: Vec<usize> =
                    fp.corners().iter().enumerate().filter(|(_, c)| !map.is_drivable(**c)).map(|(k, _)| k).collect();
                if !off.is_empty() {
                    let f = sc.current_frame();
                    let sit: Vec<&str> = sc.situations.iter().map(|s| s.name()).collect();
                    println!(
                        "  off {} corners {:?} v {:.1} a {:.1} ay {:.2} pos ({:.1},{:.1}) h {:.2} {:?}",
                        sc.token,
                        off,
                        f.ego.velocity.x,
                        f.ego.acceleration.x,
                        f.ego.acceleration.y,
                        f.ego.pose.x,
                        f.ego.pose.y,
                        f.ego.pose.heading,
                        sit
                    );
                }
            }
        }
    }
    let report = apply_filter(&mut world, &cfg, seed);
    println!("{n_before} scenes simulated in {sim_s:.1} s; events {ev:?}; violations {:?}", world.violations());
    println!("{report:?}");
    let test: Vec<_> = world
        .logs
        .iter()
        .filter(|l| every_split || world.splits.test.contains(&l.log_name))
        .flat_map(|l| l.scenes.iter().cloned())
        .collect();
    println!("{}", summarize(test.iter()));
    let maps = world.maps.iter().map(|m| (m.name.clone(), Map::new(m.clone()))).collect();
    let set = SceneSet { scenes: test, maps };
    let train: Vec<_> = world
        .logs
        .iter()
        .filter(|l| world.splits.train.contains(&l.log_name))
        .flat_map(|l| l.scenes.iter().cloned())
        .collect();
    let knn = drivestack_pdm::baselines::EgoKnn::fit(&train, 5).expect("fits");
    let planners: [&dyn ScenePlanner; 4] =
        [&BaselinePlanner::Expert, &BaselinePlanner::ConstantVelocity, &BaselinePlanner::PdmClosed, &knn];
    let scores = evaluate(&set, &planners, V2Options::default(), &|| ());
    for s in &scores {
        let m = s.summary();
        println!("{:<18} {:?} pdms {:?}", s.planner, m.means, m.pdms_v1);
    }
    if labels {
        // Which multiplier the expert's own plan breaks, per situation of the scene.
        for ((row, scene), _) in scores[0].rows.iter().zip(&set.scenes).zip(0..) {
            let Some(v2) = &row.v2 else { continue };
            let r = &v2.raw;
            if r.nc < 1.0 || r.dac < 1.0 || r.ddc < 1.0 || r.tlc < 1.0 {
                let sit: Vec<&str> = scene.situations.iter().map(|s| s.name()).collect();
                println!(
                    "label error {} nc {} dac {} ddc {} tlc {} v {:.1} {:?}",
                    row.token,
                    r.nc,
                    r.dac,
                    r.ddc,
                    r.tlc,
                    scene.current_frame().ego.velocity.x,
                    sit
                );
            }
        }
    }
    if std::env::var_os("PROBE_V1").is_some() {
        // The expert's v1 sub-scores (PDMS = NC·DAC·(5·EP + 5·TTC + 2·C)/12), with the comfort failures listed.
        let (mut n, mut sum) = (0usize, [0.0f64; 6]);
        // v1 EP of the expert split by whether the PDM-Closed reference breaks TLC or DDC (v2 drops such a
        // reference from the EP normaliser, v1 keeps it): (scenes, sum of EP) for (clean, breaking).
        let mut by_ref = [(0usize, 0.0f64); 2];
        for (scene, pdm) in set.scenes.iter().zip(&scores[2].rows) {
            let map = &set.maps[&scene.map_name];
            let Ok(cache) = drivestack_pdm::MetricCache::from_scene(scene, map) else { continue };
            if !cache.has_v1_horizon() {
                continue;
            }
            let Ok(prepared) = drivestack_pdm::PreparedCache::new(&cache) else { continue };
            let Ok(r) = prepared.score_v1(&cache.trajectory) else { continue };
            n += 1;
            let breaks = pdm.v2.as_ref().is_some_and(|v| v.raw.tlc < 1.0 || v.raw.ddc < 1.0);
            by_ref[breaks as usize].0 += 1;
            by_ref[breaks as usize].1 += r.ep;
            for (k, x) in [r.nc, r.dac, r.ttc, r.c, r.ep, r.pdms].into_iter().enumerate() {
                sum[k] += x;
            }
            if r.c < 1.0 {
                let f = scene.current_frame();
                let sit: Vec<&str> = scene.situations.iter().map(|s| s.name()).collect();
                let acc: Vec<String> = scene.frames[scene.current_index()..]
                    .iter()
                    .map(|fr| format!("{:.1}", fr.ego.acceleration.x))
                    .collect();
                println!(
                    "v1 comfort fail {} v {:.1} a {:.1} future a {:?} {:?}",
                    scene.token, f.ego.velocity.x, f.ego.acceleration.x, acc, sit
                );
            }
        }
        let m: Vec<String> = sum.iter().map(|x| format!("{:.3}", x / n.max(1) as f64)).collect();
        println!("expert v1 over {n}: nc dac ttc c ep pdms = {m:?}");
        for (k, (c, ep)) in by_ref.iter().enumerate() {
            let what = if k == 0 { "keeps TLC and DDC" } else { "breaks TLC or DDC" };
            println!("  PDM-Closed {what}: {c} scenes, expert v1 EP {:.3}", ep / (*c).max(1) as f64);
        }
    }
    // The expert's mean EP and EPDMS per situation (a scene counts for each of its situations).
    let mut by: std::collections::BTreeMap<&str, (usize, f64, f64)> = Default::default();
    for (row, scene) in scores[0].rows.iter().zip(&set.scenes) {
        let Some(v2) = &row.v2 else { continue };
        let mut names: Vec<&str> = scene.situations.iter().map(|s| s.name()).collect();
        names.push("(all)");
        if scene.situations.is_empty() {
            names.push("(none)");
        }
        for n in names {
            let e = by.entry(n).or_default();
            e.0 += 1;
            e.1 += v2.scores.ep;
            e.2 += v2.epdms;
        }
    }
    for (n, (c, ep, epdms)) in &by {
        let c = *c as f64;
        println!(
            "  {n:<20} {c:>5} ep {:.3} epdms {:.3} ep-loss share {:.3}",
            ep / c,
            epdms / c,
            (c - ep) / set.scenes.len() as f64
        );
    }
    if std::env::var_os("PROBE_ROWS").is_some() {
        for ((row, scene), pdm) in scores[0].rows.iter().zip(&set.scenes).zip(&scores[2].rows) {
            let Some(v2) = &row.v2 else { continue };
            if v2.scores.ep < 0.9 || v2.epdms < 0.9 {
                let f = scene.current_frame();
                let sit: Vec<&str> = scene.situations.iter().map(|s| s.name()).collect();
                println!(
                    "{} ep {:.2} epdms {:.2} v {:.1} a {:.1} end {:.1} pdm end {:.1} {:?}",
                    row.token,
                    v2.scores.ep,
                    v2.epdms,
                    f.ego.velocity.x,
                    f.ego.acceleration.x,
                    row.trajectory.last().map_or(0.0, |p| p[0]),
                    pdm.trajectory.last().map_or(0.0, |p| p[0]),
                    sit
                );
                if std::env::var_os("PROBE_FUTURE").is_some() && f.ego.velocity.x < 0.5 {
                    for fr in &scene.frames[scene.current_index()..] {
                        let near = nearby(fr, 25.0, 6.0);
                        println!(
                            "   v {:.2} a {:.2} lights {} near {:?}",
                            fr.ego.velocity.x,
                            fr.ego.acceleration.x,
                            fr.traffic_lights.iter().filter(|t| t.state == drivestack_scene::LightState::Red).count(),
                            near
                        );
                    }
                }
            }
        }
    }
}

/// The agents of a frame from 2 m behind to `ahead` m ahead of the ego and within `side` m of its axis, with their
/// ego-frame position and speed.
fn nearby(fr: &drivestack_scene::Frame, ahead: f64, side: f64) -> Vec<String> {
    let e = fr.ego.pose;
    fr.agents
        .iter()
        .filter_map(|a| {
            let r = e.inverse_transform_point(a.pose.position());
            (r.x > -2.0 && r.x < ahead && r.y.abs() < side)
                .then(|| format!("{:?}@({:.1},{:.1}) v{:.1}", a.kind, r.x, r.y, a.velocity.norm()))
        })
        .collect()
}

#[allow(dead_code)]
fn route_turns(world: &drivestack_world::World) {
    for log in &world.logs {
        let map = Map::new(world.maps[log.map_index].clone());
        let Some(s) = log.scenes.first() else { continue };
        let turns: Vec<String> = s.frames[0]
            .roadblock_ids
            .iter()
            .filter_map(|b| map.roadblock_connector(*b))
            .map(|c| {
                c.lane_connector_ids
                    .iter()
                    .filter_map(|id| map.connector(*id))
                    .map(|lc| format!("{:?}", lc.turn))
                    .next()
                    .unwrap_or_default()
            })
            .collect();
        let cmds: Vec<String> =
            log.scenes.iter().map(|s| format!("{:?}", s.current_frame().ego.driving_command)).collect();
        let left = cmds.iter().filter(|c| c.contains("Left")).count();
        let start = s.frames[0].roadblock_ids[0];
        let outs: Vec<String> = map
            .roadblock(start)
            .map(|rb| {
                rb.outgoing
                    .iter()
                    .filter_map(|o| map.roadblock_connector(*o))
                    .map(|c| {
                        format!(
                            "{:?}",
                            c.lane_connector_ids.iter().filter_map(|id| map.connector(*id)).map(|l| l.turn).next()
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        println!(
            "{} route {:?} turns {:?} start outgoing {:?} left-cmd scenes {} of {}",
            log.log_name,
            s.frames[0].roadblock_ids,
            turns,
            outs,
            left,
            cmds.len()
        );
    }
}
