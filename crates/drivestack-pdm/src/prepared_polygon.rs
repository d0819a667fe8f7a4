//! Map polygons prepared for the scorer's many point-in-polygon tests (PDMS.md §4.2: every corner, centre and
//! rear axle of every proposal at every step is tested against the nearby map polygons).
//!
//! [`PreparedPolygon::contains`] returns exactly what [`Polygon::contains`] returns (strict containment, a
//! point on any ring's boundary is outside): the same boundary tolerance, the same crossing rule and the same
//! floating-point expressions. It is faster because of what it does not compute:
//! - each edge's vector and length are computed once, not per query;
//! - the boundary test of an edge (a cross product and two lengths) runs only when the point lies in the
//!   edge's bounding box, which the boundary test requires anyway (the original evaluates the cross product
//!   first, then the box);
//! - a point above or below a ring's bounds is outside it (no edge can straddle it or contain it), and so is
//!   a point left or right of the bounds by more than a margin a million times any rounding error of the
//!   crossing abscissa (no crossing, or an even number of them);
//! - likewise an edge's crossing test needs no division when the point lies clearly left or right of the
//!   edge's x range (its crossing abscissa lies in that range up to rounding).

use drivestack_scene::geom::{Point2, Polygon};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Inside,
    Boundary,
    Outside,
}

#[derive(Debug, Clone)]
struct Edge {
    a: Point2,
    b: Point2,
    /// `b − a` and its length, as the boundary test computes them.
    d: Point2,
    d_norm: f64,
    lo: Point2,
    hi: Point2,
    /// x margin beyond which the crossing test is decided without computing the abscissa.
    margin: f64,
}

#[derive(Debug, Clone)]
struct Ring {
    edges: Vec<Edge>,
    lo: Point2,
    hi: Point2,
    /// x margin of the bounds test (see the module doc).
    margin: f64,
}

impl Ring {
    fn new(points: &[Point2]) -> Self {
        let n = points.len();
        // A ring of fewer than 3 vertices contains nothing: no edges, and bounds that reject every point.
        if n < 3 {
            let inf = Point2::new(f64::INFINITY, f64::INFINITY);
            return Self { edges: Vec::new(), lo: inf, hi: -inf, margin: 0.0 };
        }
        let edges: Vec<Edge> = (0..n)
            .map(|i| {
                let (a, b) = (points[i], points[(i + 1) % n]);
                let d = b - a;
                Edge {
                    a,
                    b,
                    d,
                    d_norm: d.norm(),
                    lo: Point2::new(a.x.min(b.x), a.y.min(b.y)),
                    hi: Point2::new(a.x.max(b.x), a.y.max(b.y)),
                    margin: 1e-9 * (1.0 + a.x.abs().max(b.x.abs())),
                }
            })
            .collect();
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        let margin = 1e-9 * (1.0 + lo.x.abs().max(hi.x.abs()));
        Self { edges, lo, hi, margin }
    }

    fn side(&self, p: Point2) -> Side {
        if p.y < self.lo.y || p.y > self.hi.y || p.x > self.hi.x + self.margin || p.x < self.lo.x - self.margin {
            return Side::Outside;
        }
        let mut inside = false;
        for e in &self.edges {
            // The boundary test of `Polygon` (`on_segment`), box first.
            if p.x >= e.lo.x && p.x <= e.hi.x && p.y >= e.lo.y && p.y <= e.hi.y {
                let ap = p - e.a;
                let cross = e.d.cross(ap);
                // Written as the original's "off the line" test so that NaN counts as on it, as there.
                let off_line = cross.abs() > 1e-12 * (1.0 + e.d_norm * ap.norm());
                if !off_line {
                    return Side::Boundary;
                }
            }
            let (a, b) = (e.a, e.b);
            if (a.y > p.y) != (b.y > p.y) {
                // The crossing abscissa lies in the edge's x range up to a rounding error far below the
                // margin: a point clearly left of the range crosses, one clearly right does not.
                let crosses = if p.x < e.lo.x - e.margin {
                    true
                } else if p.x > e.hi.x + e.margin {
                    false
                } else {
                    p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y)
                };
                if crosses {
                    inside = !inside;
                }
            }
        }
        if inside {
            Side::Inside
        } else {
            Side::Outside
        }
    }
}

/// A polygon with holes, prepared for point queries.
#[derive(Debug, Clone)]
pub struct PreparedPolygon {
    exterior: Ring,
    holes: Vec<Ring>,
}

impl PreparedPolygon {
    pub fn new(polygon: &Polygon) -> Self {
        Self { exterior: Ring::new(&polygon.exterior), holes: polygon.holes.iter().map(|h| Ring::new(h)).collect() }
    }

    fn side(&self, p: Point2) -> Side {
        match self.exterior.side(p) {
            Side::Inside => {
                for h in &self.holes {
                    match h.side(p) {
                        Side::Inside => return Side::Outside,
                        Side::Boundary => return Side::Boundary,
                        Side::Outside => {}
                    }
                }
                Side::Inside
            }
            other => other,
        }
    }

    /// Strict containment, equal to [`Polygon::contains`].
    pub fn contains(&self, p: Point2) -> bool {
        self.side(p) == Side::Inside
    }

    /// Containment including the boundary, equal to [`Polygon::covers`].
    pub fn covers(&self, p: Point2) -> bool {
        self.side(p) != Side::Outside
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::lcg;

    /// A star-shaped ring (concave) with `n` vertices around `c`.
    fn star(c: Point2, n: usize, r0: f64, r1: f64, rot: f64) -> Vec<Point2> {
        (0..n)
            .map(|i| {
                let a = rot + i as f64 * std::f64::consts::TAU / n as f64;
                let r = if i % 2 == 0 { r0 } else { r1 };
                Point2::new(c.x + r * a.cos(), c.y + r * a.sin())
            })
            .collect()
    }

    fn assert_same(poly: &Polygon, p: Point2) {
        let prep = PreparedPolygon::new(poly);
        assert_eq!(prep.contains(p), poly.contains(p), "contains {p:?}");
        assert_eq!(prep.covers(p), poly.covers(p), "covers {p:?}");
    }

    #[test]
    fn equals_polygon_queries_on_random_vertex_edge_and_interior_points() {
        let mut rnd = lcg(7);
        let c = Point2::new(664_300.25, 3_997_120.5);
        let poly = Polygon::with_holes(
            star(c, 14, 12.0, 5.0, 0.3),
            vec![
                star(c, 6, 2.0, 1.5, 0.1),
                vec![c + Point2::new(3.0, 0.0), c + Point2::new(3.5, 0.0), c + Point2::new(3.2, 0.4)],
            ],
        );
        let rings: Vec<&Vec<Point2>> = std::iter::once(&poly.exterior).chain(poly.holes.iter()).collect();
        let mut n_inside = 0;
        for _ in 0..4000 {
            // Random points in and around the bounds.
            let p = Point2::new(c.x + (rnd() - 0.5) * 30.0, c.y + (rnd() - 0.5) * 30.0);
            assert_same(&poly, p);
            n_inside += poly.contains(p) as usize;
        }
        assert!(n_inside > 200, "the sample reaches the interior ({n_inside})");
        for r in &rings {
            for i in 0..r.len() {
                let (a, b) = (r[i], r[(i + 1) % r.len()]);
                // Vertices, points on edges, and points a hair off the edges.
                assert_same(&poly, a);
                for t in [0.25, 0.5, 0.9] {
                    let q = a + (b - a) * t;
                    assert_same(&poly, q);
                    let n = (b - a).perp() * (1e-9 / (b - a).norm());
                    assert_same(&poly, q + n);
                    assert_same(&poly, q - n);
                }
                // Same height as a vertex (horizontal ray through it), left and right of the ring.
                assert_same(&poly, Point2::new(c.x - 40.0, a.y));
                assert_same(&poly, Point2::new(c.x + 40.0, a.y));
            }
        }
    }

    #[test]
    fn axis_aligned_boundaries_and_degenerate_rings() {
        let rect = Polygon::rectangle(Point2::new(0.0, 0.0), Point2::new(50.0, 3.5));
        for p in [
            Point2::new(0.0, 1.0),
            Point2::new(50.0, 1.0),
            Point2::new(25.0, 3.5),
            Point2::new(25.0, 0.0),
            Point2::new(25.0, 1.75),
            Point2::new(-1e-10, 1.0),
            Point2::new(50.0 + 1e-10, 3.5),
            Point2::new(f64::NAN, 1.0),
        ] {
            assert_same(&rect, p);
        }
        let two = Polygon::new(vec![Point2::new(0.0, 0.0), Point2::new(1.0, 1.0)]);
        assert_same(&two, Point2::new(0.5, 0.5));
        assert!(!PreparedPolygon::new(&two).covers(Point2::new(0.5, 0.5)));
    }
}
