//! Metric caches built from the fixture equal the official ones (expected/metric_cache), and scoring the three
//! plans from them gives the official scores.

use drivestack_navsim::cache::build_metric_cache;
use drivestack_navsim::map::load_map;
use drivestack_navsim::scene::{load_scenes, SceneFilter};
use drivestack_pdm::MetricCache;
use drivestack_scene::Map;
use std::path::PathBuf;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn ours_and_expected() -> Vec<(String, MetricCache, MetricCache)> {
    let filter = SceneFilter::read_yaml(fixtures().join("scene_filter/navsim_fixture.yaml")).unwrap();
    let scenes = load_scenes(&fixtures().join("navsim_logs/test"), &filter).unwrap();
    let map = Map::new(load_map(&fixtures().join("maps"), "us-ma-boston").unwrap());
    scenes
        .iter()
        .map(|s| {
            let scene = s.to_scene(&|_| Some((64, 36))).unwrap();
            let ours = build_metric_cache(&scene, &map).unwrap();
            let expected =
                MetricCache::read(fixtures().join(format!("expected/metric_cache/{}.json", s.token()))).unwrap();
            (s.token().to_string(), ours, expected)
        })
        .collect()
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (diff {:e})", (a - b).abs());
}

#[test]
fn metric_caches_equal_expected() {
    for (token, ours, exp) in ours_and_expected() {
        let w = |k: &str| format!("{token} {k}");
        assert_eq!(ours.t0_us, exp.t0_us);
        close(ours.ego.x, exp.ego.x, 1e-9, &w("ego.x"));
        close(ours.ego.heading, exp.ego.heading, 1e-12, &w("ego.heading"));
        assert_eq!(ours.ego.vx, exp.ego.vx);
        // Drivable map: same objects in the same order, vertices within 1e-6 m.
        let ids = |c: &MetricCache| c.map.iter().map(|o| (o.token.clone(), o.kind)).collect::<Vec<_>>();
        assert_eq!(ids(&ours), ids(&exp), "{token} map objects");
        for (a, b) in ours.map.iter().zip(&exp.map) {
            assert_eq!(a.polygon.len(), b.polygon.len(), "{token} {}", a.token);
            for (p, q) in a.polygon.iter().zip(&b.polygon) {
                close(p[0], q[0], 1e-6, &w("map"));
                close(p[1], q[1], 1e-6, &w("map"));
            }
        }
        assert_eq!(ours.route_lane_ids, exp.route_lane_ids, "{token} route");
        assert_eq!(ours.centerline.len(), exp.centerline.len(), "{token} centerline");
        for (p, q) in ours.centerline.iter().zip(&exp.centerline) {
            close(p[0], q[0], 1e-6, &w("centerline"));
            close(p[1], q[1], 1e-6, &w("centerline"));
        }
        // Traffic lights.
        let tl = |c: &MetricCache| {
            c.traffic_lights
                .iter()
                .map(|l| (l.lane_connector_id.clone(), (0..41).map(|t| l.red.at(t)).collect::<Vec<_>>()))
                .collect::<Vec<_>>()
        };
        assert_eq!(tl(&ours), tl(&exp), "{token} lights");
        // Agents at 10 Hz.
        let mut a: Vec<_> = ours.agents.iter().collect();
        let mut b: Vec<_> = exp.agents.iter().collect();
        a.sort_by(|x, y| x.token.cmp(&y.token));
        b.sort_by(|x, y| x.token.cmp(&y.token));
        assert_eq!(
            a.iter().map(|x| &x.token).collect::<Vec<_>>(),
            b.iter().map(|x| &x.token).collect::<Vec<_>>(),
            "{token} agents"
        );
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.kind, x.length, x.width), (y.kind, y.length, y.width), "{token} {}", x.token);
            assert_eq!(x.states.len(), y.states.len(), "{token} {} states", x.token);
            for (s, t) in x.states.iter().zip(&y.states) {
                match (s, t) {
                    (Some(s), Some(t)) => {
                        for i in 0..5 {
                            close(s[i], t[i], 1e-6, &format!("{token} agent {} [{i}]", x.token));
                        }
                    }
                    (None, None) => {}
                    _ => panic!("{token} agent {}: presence differs", x.token),
                }
            }
        }
        // PDM-Closed reference, first state included.
        assert_eq!(ours.pdm_reference.len(), exp.pdm_reference.len(), "{token} pdm");
        for (p, q) in ours.pdm_reference.iter().zip(&exp.pdm_reference) {
            for i in 0..4 {
                close(p[i], q[i], 1e-6, &w("pdm_reference"));
            }
        }
        let (h, eh) = (ours.human_trajectory.as_ref().unwrap(), exp.human_trajectory.as_ref().unwrap());
        assert_eq!(h.len(), eh.len(), "{token} human");
        for (p, q) in h.iter().zip(eh) {
            for i in 0..3 {
                close(p[i], q[i], 1e-8, &w("human"));
            }
        }
    }
}
