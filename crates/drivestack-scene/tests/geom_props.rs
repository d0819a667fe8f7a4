//! Property tests of the geometry module: SE(2)/SE(3) algebra, containment under rigid motion, box and polygon
//! intersection, polyline projection, angle unwrapping and wrapping.
//!
//! Near-degenerate cases (a point within 1e-6 m of a boundary, boxes within 1e-6 m of touching) are skipped:
//! there the answer legitimately depends on rounding.

use drivestack_scene::geom::{
    interpolate_heading, normalize_angle, principal_value, unwrap_angles, Mat3, OrientedBox, Point2, Polygon, Polyline,
    Pose2, Pose3, Quaternion, Ring,
};
use proptest::collection::vec;
use proptest::prelude::*;
use std::f64::consts::{PI, TAU};

const EPS: f64 = 1e-9;

fn pose2(range: f64) -> impl Strategy<Value = Pose2> {
    (-range..range, -range..range, -10.0..10.0f64).prop_map(|(x, y, h)| Pose2::new(x, y, h))
}

fn point(range: f64) -> impl Strategy<Value = Point2> {
    (-range..range, -range..range).prop_map(|(x, y)| Point2::new(x, y))
}

/// A rotation from a random (non-degenerate) quaternion and a translation.
fn pose3() -> impl Strategy<Value = Pose3> {
    ((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64), (-50.0..50.0f64, -50.0..50.0f64, -50.0..50.0f64))
        .prop_filter("quaternion far from zero", |((w, x, y, z), _)| w * w + x * x + y * y + z * z > 0.01)
        .prop_map(|((w, x, y, z), (a, b, c))| Pose3 {
            rotation: Quaternion { w, x, y, z }.to_matrix(),
            translation: [a, b, c],
        })
}

fn angle_dist(a: f64, b: f64) -> f64 {
    normalize_angle(a - b).abs()
}

fn assert_pose_eq(a: Pose2, b: Pose2, tol: f64) -> Result<(), TestCaseError> {
    prop_assert!((a.x - b.x).abs() < tol && (a.y - b.y).abs() < tol, "{a:?} vs {b:?}");
    prop_assert!(angle_dist(a.heading, b.heading) < tol, "{a:?} vs {b:?}");
    Ok(())
}

fn mat_close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
    (0..3).all(|i| (0..3).all(|j| (a[i][j] - b[i][j]).abs() < tol))
}

const I3: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A star-shaped ring around `c`: vertex k at angle 2π(k + jitter_k)/n and radius r_k (a simple polygon).
fn star_ring(c: Point2, jitter: &[f64], radii: &[f64]) -> Ring {
    let n = radii.len() as f64;
    jitter
        .iter()
        .zip(radii)
        .enumerate()
        .map(|(k, (&j, &r))| c + Point2::from_angle(TAU * (k as f64 + j) / n) * r)
        .collect()
}

/// Star-shaped polygons around a centre in ±20 m (returned too): 6–11 vertices at radii 2–5 m (jitter < ½ step,
/// so every edge stays more than 1.4 m from the centre) and optionally a star-shaped hole of radii 0.3–1 m.
fn star_polygon_with_center() -> impl Strategy<Value = (Polygon, Point2)> {
    (point(20.0), 6..12usize, 5..9usize, any::<bool>())
        .prop_flat_map(|(c, n, m, holed)| {
            (Just(c), vec(0.0..0.5f64, n), vec(2.0..5.0f64, n), vec(0.0..0.5f64, m), vec(0.3..1.0f64, m), Just(holed))
        })
        .prop_map(|(c, j, r, hj, hr, holed)| {
            let holes = if holed { vec![star_ring(c, &hj, &hr)] } else { vec![] };
            (Polygon::with_holes(star_ring(c, &j, &r), holes), c)
        })
}

fn star_polygon() -> impl Strategy<Value = Polygon> {
    star_polygon_with_center().prop_map(|(p, _)| p)
}

fn segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    let d = b - a;
    let l2 = d.dot(d);
    let t = if l2 > 0.0 { ((p - a).dot(d) / l2).clamp(0.0, 1.0) } else { 0.0 };
    p.distance(a + d * t)
}

fn ring_segments(r: &[Point2]) -> impl Iterator<Item = (Point2, Point2)> + '_ {
    (0..r.len()).map(move |i| (r[i], r[(i + 1) % r.len()]))
}

fn boundary_distance(poly: &Polygon, p: Point2) -> f64 {
    std::iter::once(&poly.exterior)
        .chain(&poly.holes)
        .flat_map(|r| ring_segments(r))
        .map(|(a, b)| segment_distance(p, a, b))
        .fold(f64::INFINITY, f64::min)
}

/// Winding number of a ring around `p` (an oracle independent of the crate's ray casting).
fn winding(r: &[Point2], p: Point2) -> i32 {
    let mut w = 0;
    for (a, b) in ring_segments(r) {
        let cross = (b - a).cross(p - a);
        if a.y <= p.y {
            if b.y > p.y && cross > 0.0 {
                w += 1;
            }
        } else if b.y <= p.y && cross < 0.0 {
            w -= 1;
        }
    }
    w
}

fn inside_by_winding(poly: &Polygon, p: Point2) -> bool {
    winding(&poly.exterior, p) != 0 && poly.holes.iter().all(|h| winding(h, p) == 0)
}

fn oriented_box() -> impl Strategy<Value = OrientedBox> {
    (pose2(8.0), 0.5..6.0f64, 0.5..3.0f64).prop_map(|(c, l, w)| OrientedBox::new(c, l, w))
}

/// The largest gap between the boxes' projections over the four SAT axes: > 0 apart, ≤ 0 overlapping.
fn sat_margin(a: &OrientedBox, b: &OrientedBox) -> f64 {
    let axes = [a.center.direction(), a.center.direction().perp(), b.center.direction(), b.center.direction().perp()];
    let proj = |c: [Point2; 4], ax: Point2| {
        c.iter().map(|p| p.dot(ax)).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)))
    };
    axes.iter()
        .map(|&ax| {
            let ((a0, a1), (b0, b1)) = (proj(a.corners(), ax), proj(b.corners(), ax));
            (b0 - a1).max(a0 - b1)
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// A polyline as a random walk: 2–8 points, steps of 1–10 m, turns of at most 2.5 rad.
fn polyline() -> impl Strategy<Value = Polyline> {
    (point(50.0), -PI..PI, vec((1.0..10.0f64, -2.5..2.5f64), 1..8)).prop_map(|(start, h0, steps)| {
        let mut pts = vec![start];
        let mut h = h0;
        for (len, turn) in steps {
            let last = *pts.last().expect("non-empty");
            pts.push(last + Point2::from_angle(h) * len);
            h += turn;
        }
        Polyline::new(pts)
    })
}

fn polyline_distance(l: &Polyline, p: Point2) -> f64 {
    l.points().windows(2).map(|w| segment_distance(p, w[0], w[1])).fold(f64::INFINITY, f64::min)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn pose2_compose_with_inverse_is_identity(p in pose2(1e3)) {
        assert_pose_eq(p.compose(p.inverse()), Pose2::IDENTITY, EPS)?;
        assert_pose_eq(p.inverse().compose(p), Pose2::IDENTITY, EPS)?;
        assert_pose_eq(p.inverse().inverse(), p, EPS)?;
        prop_assert!(p.inverse().heading > -PI - EPS && p.inverse().heading <= PI + EPS);
    }

    #[test]
    fn pose2_compose_is_associative(a in pose2(1e2), b in pose2(1e2), c in pose2(1e2)) {
        assert_pose_eq(a.compose(b).compose(c), a.compose(b.compose(c)), 1e-9)?;
    }

    #[test]
    fn pose3_compose_with_inverse_is_identity(p in pose3(), q in [-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64]) {
        for id in [p.compose(&p.inverse()), p.inverse().compose(&p)] {
            prop_assert!(mat_close(&id.rotation, &I3, 1e-12), "{id:?}");
            prop_assert!(id.translation.iter().all(|t| t.abs() < 1e-12), "{id:?}");
        }
        let back = p.inverse().transform_point(p.transform_point(q));
        prop_assert!((0..3).all(|i| (back[i] - q[i]).abs() < 1e-12), "{back:?} vs {q:?}");
        // A rigid transform keeps distances.
        let o = p.transform_point([0.0; 3]);
        let pq = p.transform_point(q);
        let d = ((pq[0] - o[0]).powi(2) + (pq[1] - o[1]).powi(2) + (pq[2] - o[2]).powi(2)).sqrt();
        prop_assert!((d - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn pose3_compose_matches_applying_in_turn(a in pose3(), b in pose3(), q in [-5.0..5.0f64, -5.0..5.0f64, -5.0..5.0f64]) {
        let one = a.compose(&b).transform_point(q);
        let two = a.transform_point(b.transform_point(q));
        prop_assert!((0..3).all(|i| (one[i] - two[i]).abs() < 1e-10), "{one:?} vs {two:?}");
    }

    #[test]
    fn quaternion_yaw_round_trips(yaw in -PI..PI) {
        prop_assert!(angle_dist(Quaternion::from_yaw(yaw).yaw(), yaw) < 1e-12);
    }

    #[test]
    fn relative_undoes_compose(a in pose2(1e3), b in pose2(1e3)) {
        // a ∘ (a⁻¹ ∘ b) = b, and a⁻¹ ∘ (a ∘ b) = b.
        assert_pose_eq(a.compose(a.relative(b)), b, 1e-9)?;
        assert_pose_eq(a.relative(a.compose(b)), b, 1e-9)?;
        assert_pose_eq(a.relative(b), a.inverse().compose(b), 1e-9)?;
    }

    #[test]
    fn transform_point_and_its_inverse(p in pose2(1e3), q in point(1e3)) {
        let there = p.transform_point(q);
        let back = p.inverse_transform_point(there);
        prop_assert!(back.distance(q) < 1e-9, "{back:?} vs {q:?}");
        let back = p.transform_point(p.inverse_transform_point(q));
        prop_assert!(back.distance(q) < 1e-9, "{back:?} vs {q:?}");
        prop_assert!(p.inverse().transform_point(q).distance(p.inverse_transform_point(q)) < 1e-9);
        prop_assert!((there.distance(p.position()) - q.norm()).abs() < 1e-9, "rigid");
    }

    #[test]
    fn containment_is_invariant_under_rigid_motion(poly in star_polygon(), q in point(6.0), t in pose2(100.0)) {
        let c = poly.centroid();
        let q = c + q;
        prop_assume!(boundary_distance(&poly, q) > 1e-6);
        let inside = poly.contains(q);
        prop_assert_eq!(inside, inside_by_winding(&poly, q), "oracle");
        prop_assert_eq!(inside, poly.covers(q), "off the boundary, covers = contains");
        let moved = poly.map_points(|p| t.transform_point(p));
        prop_assert_eq!(moved.contains(t.transform_point(q)), inside);
        prop_assert!((moved.area() - poly.area()).abs() < 1e-9 * poly.area().max(1.0));
    }

    #[test]
    fn vertices_and_edge_midpoints_are_not_strictly_contained(poly in star_polygon()) {
        for r in std::iter::once(&poly.exterior).chain(&poly.holes) {
            for (a, b) in ring_segments(r) {
                let mid = a.lerp(b, 0.5);
                prop_assert!(!poly.contains(a) && poly.covers(a), "vertex {a:?}");
                prop_assert!(!poly.contains(mid) && poly.covers(mid), "edge midpoint {mid:?}");
            }
        }
        // Points just inside the exterior (towards the centre) are contained; just outside are not.
        let c = poly.centroid();
        for &v in &poly.exterior {
            let d = (c - v) * (1.0 / c.distance(v));
            prop_assert!(poly.contains(v + d * 1e-3), "inside near {v:?}");
            prop_assert!(!poly.covers(v - d * 1e-3), "outside near {v:?}");
        }
    }

    #[test]
    fn box_intersection_agrees_with_polygons_and_is_symmetric(a in oriented_box(), b in oriented_box()) {
        prop_assume!(sat_margin(&a, &b).abs() > 1e-6);
        let by_sat = a.intersects(&b);
        prop_assert_eq!(by_sat, sat_margin(&a, &b) <= 0.0);
        prop_assert_eq!(by_sat, a.polygon().intersects(&b.polygon()));
        prop_assert_eq!(by_sat, b.intersects(&a));
        prop_assert_eq!(b.polygon().intersects(&a.polygon()), a.polygon().intersects(&b.polygon()));
    }

    #[test]
    fn box_corners_are_nuplans_and_contained_when_shrunk(b in oriented_box()) {
        let c = b.corners();
        let local: Vec<Point2> = c.iter().map(|&p| b.center.inverse_transform_point(p)).collect();
        let (hl, hw) = (b.length / 2.0, b.width / 2.0);
        let expected = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)];
        for (p, (x, y)) in local.iter().zip(expected) {
            prop_assert!((p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9, "{local:?}");
        }
        for &p in &c {
            prop_assert!(b.inflated(1e-6).contains(p) && !b.inflated(-1e-6).contains(p));
        }
    }

    #[test]
    fn polygon_intersects_is_symmetric(a in star_polygon_with_center(), b in star_polygon(), shift in point(8.0)) {
        let (a, c) = a;
        let b = b.map_points(|p| p - b.centroid() + c + shift);
        prop_assert_eq!(a.intersects(&b), b.intersects(&a));
        prop_assert!(a.intersects(&a));
        // The hole scaled by ½ about the star centre lies inside the hole: no shared point, either way.
        if let Some(h) = a.holes.first() {
            let inner = Polygon::new(h.iter().map(|&p| c + (p - c) * 0.5).collect());
            prop_assert!(!a.intersects(&inner) && !inner.intersects(&a));
            // Scaled by 1.4 its boundary leaves the hole, into the polygon: they intersect.
            let outer = Polygon::new(h.iter().map(|&p| c + (p - c) * 1.4).collect());
            prop_assert!(a.intersects(&outer) && outer.intersects(&a));
        }
    }

    #[test]
    fn projection_finds_the_closest_point(l in polyline(), q in point(70.0)) {
        let proj = l.project(q);
        let best = polyline_distance(&l, q);
        prop_assert!((q.distance(proj.point) - best).abs() < 1e-9, "{} vs {best}", q.distance(proj.point));
        prop_assert!(proj.station >= 0.0 && proj.station <= l.length() + 1e-9);
        let at = l.interpolate(proj.station).position();
        prop_assert!(at.distance(proj.point) < 1e-9, "interpolate(station) {at:?} vs {:?}", proj.point);
        prop_assert!(proj.lateral.abs() <= q.distance(proj.point) + 1e-9);
        prop_assert!((proj.heading - l.heading_at(proj.station)).abs() < 1e-12 || proj.station == l.stations()[proj.segment + 1]);
    }

    #[test]
    fn projection_recovers_station_and_lateral_on_a_straight_polyline(
        start in point(50.0), h in -PI..PI, gaps in vec(0.5..10.0f64, 1..6), u in 0.0..1.0f64, d in -3.0..3.0f64,
    ) {
        // Collinear vertices with uneven spacing: one straight line cut into segments.
        let mut s = 0.0;
        let mut pts = vec![start];
        for g in &gaps {
            s += g;
            pts.push(start + Point2::from_angle(h) * s);
        }
        let l = Polyline::new(pts);
        let st = u * l.length();
        let pose = l.interpolate(st);
        let q = pose.position() + pose.direction().perp() * d;
        let proj = l.project(q);
        prop_assert!((proj.station - st).abs() < 1e-9, "{} vs {st}", proj.station);
        prop_assert!((proj.lateral - d).abs() < 1e-9, "{} vs {d}", proj.lateral);
        prop_assert!(angle_dist(proj.heading, h) < 1e-9);
    }

    #[test]
    fn projection_recovers_station_and_lateral_near_a_curved_polyline(
        l in polyline(), seg in 0usize..8, u in 0.05..0.95f64, d in -0.5..0.5f64,
    ) {
        let seg = seg % (l.len() - 1);
        let st = l.stations()[seg] + u * (l.stations()[seg + 1] - l.stations()[seg]);
        let pose = l.interpolate(st);
        let q = pose.position() + pose.direction().perp() * d;
        // Only when no other segment comes as close (the walk may pass near itself, or a sharp turn may be close).
        let others = l.points().windows(2).enumerate().filter(|(i, _)| *i != seg)
            .map(|(_, w)| segment_distance(q, w[0], w[1])).fold(f64::INFINITY, f64::min);
        prop_assume!(others > d.abs() + 1e-6);
        let proj = l.project(q);
        prop_assert_eq!(proj.segment, seg);
        prop_assert!((proj.station - st).abs() < 1e-9, "{} vs {st}", proj.station);
        prop_assert!((proj.lateral - d).abs() < 1e-9, "{} vs {d}", proj.lateral);
    }

    #[test]
    fn unwrap_makes_steps_at_most_pi_and_keeps_values_mod_two_pi(
        first in -20.0..20.0f64, steps in vec(-12.0..12.0f64, 0..30), wraps in vec(-3i32..4, 30),
    ) {
        // A sequence with arbitrary jumps, each value also shifted by a random multiple of 2π.
        let mut a = vec![first];
        for (i, s) in steps.iter().enumerate() {
            let prev = *a.last().expect("non-empty");
            a.push(prev + s + TAU * wraps[i] as f64);
        }
        let u = unwrap_angles(&a);
        prop_assert_eq!(u.len(), a.len());
        prop_assert_eq!(u[0], a[0]);
        for i in 0..a.len() {
            let k = (u[i] - a[i]) / TAU;
            prop_assert!((k - k.round()).abs() < 1e-9, "u[{i}] − a[{i}] = {} is not a multiple of 2π", u[i] - a[i]);
            if i > 0 {
                prop_assert!((u[i] - u[i - 1]).abs() <= PI + 1e-9, "step {i}: {}", u[i] - u[i - 1]);
                // The step is the input step taken mod 2π into (−π, π].
                prop_assert!(angle_dist(u[i] - u[i - 1], a[i] - a[i - 1]) < 1e-9);
            }
        }
    }

    #[test]
    fn unwrap_leaves_continuous_sequences_alone(first in -20.0..20.0f64, steps in vec(-3.1..3.1f64, 0..30)) {
        let mut a = vec![first];
        for s in steps {
            let prev = *a.last().expect("non-empty");
            a.push(prev + s);
        }
        prop_assert_eq!(unwrap_angles(&a), a);
    }

    #[test]
    fn principal_value_and_normalize_ranges(a in -1e4..1e4f64) {
        let p = principal_value(a);
        // [−π, π): nuPlan's `(a + π) mod 2π − π`; rounding may give exactly π just below −π, as numpy does.
        prop_assert!((-PI..=PI).contains(&p), "{p}");
        let k = (p - a) / TAU;
        prop_assert!((k - k.round()).abs() < 1e-9);
        let n = normalize_angle(a);
        prop_assert!((-PI..=PI).contains(&n), "{n}");
        prop_assert!(angle_dist(n, a) < 1e-9 && angle_dist(p, n) < 1e-9);
    }

    #[test]
    fn principal_value_of_the_range_is_exact(a in -PI..PI) {
        prop_assert!((principal_value(a) - a).abs() < 1e-15);
        prop_assert!((principal_value(a + TAU) - a).abs() < 1e-12);
    }

    #[test]
    fn interpolate_heading_takes_the_short_arc(a in -PI..PI, b in -PI..PI, t in 0.0..1.0f64) {
        let h = interpolate_heading(a, b, t);
        prop_assert!(angle_dist(interpolate_heading(a, b, 0.0), a) < 1e-12);
        prop_assert!(angle_dist(interpolate_heading(a, b, 1.0), b) < 1e-9);
        // The arc a → h is the fraction t of the short arc a → b.
        let total = angle_dist(a, b);
        prop_assert!((angle_dist(a, h) - t * total).abs() < 1e-9, "{h}");
    }
}
