//! The scorer's fast kernels give exactly the straightforward results on the reference scenarios' real
//! geometry: prepared map polygons against `Polygon::contains` / `covers`, precomputed agent boxes against
//! `OrientedBox::intersects`, and batch scoring against one-by-one scoring (bit for bit).

mod common;

use drivestack_pdm::box_shape::BoxShape;
use drivestack_pdm::context::map_polygon;
use drivestack_pdm::prepared_polygon::PreparedPolygon;
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::geom::{OrientedBox, Point2, Pose2};

fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn caches() -> Vec<(String, MetricCache)> {
    common::scenario_names()
        .into_iter()
        .map(|n| {
            let c = MetricCache::read(common::scenario_path(&n)).expect("reference scenario");
            (n, c)
        })
        .collect()
}

#[test]
fn prepared_map_polygons_answer_like_the_polygons() {
    let mut rnd = lcg(11);
    let mut checked = 0usize;
    let mut inside = 0usize;
    for (name, cache) in caches() {
        for m in &cache.map {
            let poly = map_polygon(m);
            let prep = PreparedPolygon::new(&poly);
            let (lo, hi) = poly.bounds();
            let mut probes: Vec<Point2> = Vec::new();
            for ring in std::iter::once(&poly.exterior).chain(poly.holes.iter()) {
                for i in 0..ring.len() {
                    let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                    probes.extend([a, a + (b - a) * 0.5, a + (b - a) * 0.5 + (b - a).perp() * 1e-11]);
                    probes.push(Point2::new(lo.x - 1.0, a.y));
                }
            }
            for _ in 0..200 {
                let (u, v) = (rnd() * 1.2 - 0.1, rnd() * 1.2 - 0.1);
                probes.push(Point2::new(lo.x + (hi.x - lo.x) * u, lo.y + (hi.y - lo.y) * v));
            }
            for p in probes {
                assert_eq!(prep.contains(p), poly.contains(p), "{name} {} contains {p:?}", m.token);
                assert_eq!(prep.covers(p), poly.covers(p), "{name} {} covers {p:?}", m.token);
                checked += 1;
                inside += poly.contains(p) as usize;
            }
        }
    }
    assert!(checked > 10_000 && inside > 1_000, "{checked} probes, {inside} inside");
}

#[test]
fn precomputed_boxes_overlap_like_the_boxes() {
    let mut rnd = lcg(5);
    let mut hits = 0usize;
    let mut total = 0usize;
    for (_, cache) in caches() {
        for a in &cache.agents {
            for s in a.states.iter().flatten() {
                let agent = OrientedBox::new(Pose2::new(s[0], s[1], s[2]), a.length, a.width);
                // An ego-sized box somewhere within a few metres, at any heading.
                let ego = OrientedBox::new(
                    Pose2::new(s[0] + (rnd() - 0.5) * 8.0, s[1] + (rnd() - 0.5) * 8.0, (rnd() - 0.5) * 6.5),
                    5.176,
                    2.297,
                );
                let (sa, se) = (BoxShape::new(&agent), BoxShape::new(&ego));
                assert_eq!(sa.corners, agent.corners());
                assert_eq!(sa.intersects(&se), agent.intersects(&ego));
                hits += agent.intersects(&ego) as usize;
                total += 1;
            }
        }
    }
    assert!(hits > 50 && hits < total, "{hits} of {total} overlap");
}

#[test]
fn batch_scoring_equals_one_by_one_bit_for_bit() {
    for (name, cache) in caches() {
        let p = PreparedCache::new(&cache).expect("prepared");
        let mut trajectories = vec![cache.trajectory.clone()];
        for k in 0..7 {
            let (v, w) = (2.0 + 2.0 * k as f64, 0.04 * (k as f64 - 3.0));
            trajectories.push(
                (1..=8)
                    .map(|j| {
                        let s = v * 0.5 * j as f64;
                        let h = w * s;
                        if w == 0.0 {
                            [s, 0.0, 0.0]
                        } else {
                            [h.sin() / w, (1.0 - h.cos()) / w, h]
                        }
                    })
                    .collect(),
            );
        }
        let opts = V2Options { human_filter: true };
        let batch = p.score_v2_batch(&trajectories, opts).expect("batch");
        for (t, b) in trajectories.iter().zip(&batch) {
            let one = p.score_v2(t, opts).expect("single");
            // Debug output prints every float exactly (shortest round trip), so equal text = equal bits.
            assert_eq!(format!("{one:?}"), format!("{b:?}"), "{name}");
        }
    }
}
