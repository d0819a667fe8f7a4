//! Douglas–Peucker simplification of polylines and closed rings: drops the vertices that lie within a
//! tolerance of the chord between the vertices kept around them, so that long straight runs of a densely
//! sampled baseline or lane outline shrink to their two ends while curves keep their shape.

use super::point::Point2;

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    let d = b - a;
    let len2 = d.dot(d);
    if len2 <= 0.0 {
        return p.distance(a);
    }
    let t = ((p - a).dot(d) / len2).clamp(0.0, 1.0);
    p.distance(a + d * t)
}

/// The vertices of an open polyline that Douglas–Peucker keeps at `tolerance` (metres): always the first and
/// the last; every dropped vertex lies within `tolerance` of the simplified line.
pub fn simplify_polyline(points: &[Point2], tolerance: f64) -> Vec<Point2> {
    if points.len() <= 2 {
        return points.to_vec();
    }
    let mut keep = vec![false; points.len()];
    keep[0] = true;
    keep[points.len() - 1] = true;
    let mut stack = vec![(0usize, points.len() - 1)];
    while let Some((i, j)) = stack.pop() {
        let mut far = (0.0, i);
        for (k, p) in points.iter().enumerate().take(j).skip(i + 1) {
            let d = segment_distance(*p, points[i], points[j]);
            if d > far.0 {
                far = (d, k);
            }
        }
        if far.0 > tolerance {
            keep[far.1] = true;
            stack.push((i, far.1));
            stack.push((far.1, j));
        }
    }
    points.iter().zip(keep).filter(|(_, k)| *k).map(|(p, _)| *p).collect()
}

/// A closed ring (open form: the last vertex is not the first repeated) simplified at `tolerance`: split at its
/// first vertex and the vertex farthest from it, each half simplified. Rings of 4 vertices or fewer are kept.
pub fn simplify_ring(ring: &[Point2], tolerance: f64) -> Vec<Point2> {
    if ring.len() <= 4 {
        return ring.to_vec();
    }
    let far = (1..ring.len()).max_by(|&a, &b| ring[0].distance(ring[a]).total_cmp(&ring[0].distance(ring[b])));
    let far = far.expect("a ring of more than 4 vertices");
    let mut first = simplify_polyline(&ring[..=far], tolerance);
    let mut second: Vec<Point2> = ring[far..].to_vec();
    second.push(ring[0]);
    let second = simplify_polyline(&second, tolerance);
    first.pop();
    first.extend(&second[..second.len() - 1]);
    if first.len() < 3 {
        return ring.to_vec();
    }
    first
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_runs_shrink_and_corners_stay() {
        // An L of 1 m steps: (0,0) … (10,0) … (10,10).
        let mut pts: Vec<Point2> = (0..=10).map(|i| Point2::new(i as f64, 0.0)).collect();
        pts.extend((1..=10).map(|i| Point2::new(10.0, i as f64)));
        let s = simplify_polyline(&pts, 0.01);
        assert_eq!(s, vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0), Point2::new(10.0, 10.0)]);
        // A small bump beyond the tolerance survives; below it, it is dropped.
        let mut bumpy = pts.clone();
        bumpy[5].y = 0.05;
        // Kept: the bump and its neighbours (each lies 0.04 m off the chords through the bump).
        let kept = simplify_polyline(&bumpy, 0.01);
        assert!(kept.contains(&Point2::new(5.0, 0.05)) && kept.len() < bumpy.len(), "{kept:?}");
        assert_eq!(simplify_polyline(&bumpy, 0.1).len(), 3);
    }

    #[test]
    fn every_dropped_vertex_lies_within_tolerance_of_a_circle_arc_simplification() {
        let pts: Vec<Point2> = (0..=90)
            .map(|k| {
                let a = (k as f64).to_radians();
                Point2::new(20.0 * a.cos(), 20.0 * a.sin())
            })
            .collect();
        let s = simplify_polyline(&pts, 0.02);
        assert!(s.len() > 3 && s.len() < pts.len(), "{}", s.len());
        for p in &pts {
            let d = s.windows(2).map(|w| segment_distance(*p, w[0], w[1])).fold(f64::INFINITY, f64::min);
            assert!(d <= 0.02 + 1e-12, "{p:?} is {d} from the simplified arc");
        }
    }

    #[test]
    fn a_densely_sampled_rectangle_ring_becomes_its_corners() {
        let mut ring: Vec<Point2> = (0..=20).map(|i| Point2::new(i as f64, 0.0)).collect();
        ring.extend((1..=4).map(|i| Point2::new(20.0, i as f64)));
        ring.extend((0..20).rev().map(|i| Point2::new(i as f64, 4.0)));
        ring.extend((1..4).rev().map(|i| Point2::new(0.0, i as f64)));
        let s = simplify_ring(&ring, 0.01);
        assert_eq!(s.len(), 4, "{s:?}");
        for c in [Point2::new(0.0, 0.0), Point2::new(20.0, 0.0), Point2::new(20.0, 4.0), Point2::new(0.0, 4.0)] {
            assert!(s.contains(&c), "{c:?} kept");
        }
    }
}
