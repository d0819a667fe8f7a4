//! Polygons with holes: strict containment (shapely's `contains`), intersection tests (shapely's `intersects`),
//! area, centroid and bounds.

use super::point::Point2;
use serde::{Deserialize, Serialize};

/// A closed ring of vertices, stored without repeating the first vertex.
pub type Ring = Vec<Point2>;

/// A simple polygon with optional holes, in metres.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Polygon {
    pub exterior: Ring,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub holes: Vec<Ring>,
}

/// Where a point lies relative to one ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Inside,
    Boundary,
    Outside,
}

fn on_segment(p: Point2, a: Point2, b: Point2) -> bool {
    let cross = (b - a).cross(p - a);
    if cross.abs() > 1e-12 * (1.0 + (b - a).norm() * (p - a).norm()) {
        return false;
    }
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

fn ring_side(ring: &[Point2], p: Point2) -> Side {
    let n = ring.len();
    if n < 3 {
        return Side::Outside;
    }
    let mut inside = false;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + 1) % n];
        if on_segment(p, a, b) {
            return Side::Boundary;
        }
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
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

fn orient(a: Point2, b: Point2, c: Point2) -> f64 {
    (b - a).cross(c - a)
}

/// Whether the closed segments a–b and c–d share at least one point (touching counts).
pub fn segments_intersect(a: Point2, b: Point2, c: Point2, d: Point2) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    (d1 == 0.0 && on_segment(a, c, d))
        || (d2 == 0.0 && on_segment(b, c, d))
        || (d3 == 0.0 && on_segment(c, a, b))
        || (d4 == 0.0 && on_segment(d, a, b))
}

impl Polygon {
    pub fn new(exterior: Ring) -> Self {
        Self { exterior, holes: Vec::new() }
    }
    pub fn with_holes(exterior: Ring, holes: Vec<Ring>) -> Self {
        Self { exterior, holes }
    }
    /// An axis-aligned rectangle.
    pub fn rectangle(min: Point2, max: Point2) -> Self {
        Self::new(vec![min, Point2::new(max.x, min.y), max, Point2::new(min.x, max.y)])
    }

    fn rings(&self) -> impl Iterator<Item = &Ring> {
        std::iter::once(&self.exterior).chain(self.holes.iter())
    }

    fn side(&self, p: Point2) -> Side {
        match ring_side(&self.exterior, p) {
            Side::Outside => Side::Outside,
            Side::Boundary => Side::Boundary,
            Side::Inside => {
                for h in &self.holes {
                    match ring_side(h, p) {
                        Side::Inside => return Side::Outside,
                        Side::Boundary => return Side::Boundary,
                        Side::Outside => {}
                    }
                }
                Side::Inside
            }
        }
    }

    /// Strict containment: points on the boundary (exterior or a hole's) are outside, as in shapely's
    /// `contains` / `within`, which NAVSIM's drivable-area checks use.
    pub fn contains(&self, p: Point2) -> bool {
        self.side(p) == Side::Inside
    }

    /// Containment including the boundary (shapely's `covers`).
    pub fn covers(&self, p: Point2) -> bool {
        self.side(p) != Side::Outside
    }

    /// Whether the two polygons share at least one point, boundaries included (shapely's `intersects`).
    pub fn intersects(&self, other: &Polygon) -> bool {
        let (a0, a1) = self.bounds();
        let (b0, b1) = other.bounds();
        if a1.x < b0.x || b1.x < a0.x || a1.y < b0.y || b1.y < a0.y {
            return false;
        }
        for ra in self.rings() {
            for rb in other.rings() {
                for i in 0..ra.len() {
                    let (p, q) = (ra[i], ra[(i + 1) % ra.len()]);
                    for j in 0..rb.len() {
                        if segments_intersect(p, q, rb[j], rb[(j + 1) % rb.len()]) {
                            return true;
                        }
                    }
                }
            }
        }
        // No boundary crossing: one lies inside the other, inside a hole of the other, or apart.
        match (self.exterior.first(), other.exterior.first()) {
            (Some(&a), Some(&b)) => other.covers(a) || self.covers(b),
            _ => false,
        }
    }

    /// Whether the segment a–b shares a point with the polygon (boundary or interior).
    pub fn intersects_segment(&self, a: Point2, b: Point2) -> bool {
        if self.covers(a) || self.covers(b) {
            return true;
        }
        self.rings().any(|r| (0..r.len()).any(|i| segments_intersect(a, b, r[i], r[(i + 1) % r.len()])))
    }

    /// Signed area of a ring (positive when counter-clockwise).
    fn ring_signed_area(r: &[Point2]) -> f64 {
        let n = r.len();
        (0..n).map(|i| r[i].cross(r[(i + 1) % n])).sum::<f64>() / 2.0
    }

    /// Area, holes subtracted.
    pub fn area(&self) -> f64 {
        Self::ring_signed_area(&self.exterior).abs()
            - self.holes.iter().map(|h| Self::ring_signed_area(h).abs()).sum::<f64>()
    }

    /// Area centroid, holes subtracted (the vertex mean for a degenerate polygon).
    pub fn centroid(&self) -> Point2 {
        let (mut area, mut mx, mut my) = (0.0, 0.0, 0.0);
        for (k, r) in self.rings().enumerate() {
            let a = Self::ring_signed_area(r);
            let s = a.signum() * if k == 0 { 1.0 } else { -1.0 };
            let n = r.len();
            for i in 0..n {
                let (p, q) = (r[i], r[(i + 1) % n]);
                let c = p.cross(q);
                mx += s * (p.x + q.x) * c / 6.0;
                my += s * (p.y + q.y) * c / 6.0;
            }
            area += s * a;
        }
        if area.abs() < 1e-15 {
            let n = self.exterior.len().max(1) as f64;
            let sum = self.exterior.iter().fold(Point2::default(), |acc, &p| acc + p);
            return sum * (1.0 / n);
        }
        Point2::new(mx / area, my / area)
    }

    /// Axis-aligned bounds (min, max) of the exterior.
    pub fn bounds(&self) -> (Point2, Point2) {
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in &self.exterior {
            lo.x = lo.x.min(p.x);
            lo.y = lo.y.min(p.y);
            hi.x = hi.x.max(p.x);
            hi.y = hi.y.max(p.y);
        }
        (lo, hi)
    }

    /// The polygon with every vertex mapped by `f` (e.g. a rigid motion).
    pub fn map_points(&self, f: impl Fn(Point2) -> Point2) -> Polygon {
        Polygon {
            exterior: self.exterior.iter().map(|&p| f(p)).collect(),
            holes: self.holes.iter().map(|h| h.iter().map(|&p| f(p)).collect()).collect(),
        }
    }

    /// Whether every coordinate is finite and every ring has at least 3 vertices.
    pub fn is_valid(&self) -> bool {
        self.rings().all(|r| r.len() >= 3 && r.iter().all(|p| p.is_finite()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: f64, h: f64) -> Ring {
        vec![Point2::new(c - h, c - h), Point2::new(c + h, c - h), Point2::new(c + h, c + h), Point2::new(c - h, c + h)]
    }

    #[test]
    fn strict_containment_and_holes() {
        let p = Polygon::with_holes(square(0.0, 2.0), vec![square(0.0, 0.5)]);
        assert!(p.contains(Point2::new(1.0, 1.0)));
        assert!(!p.contains(Point2::new(0.0, 0.0)), "inside the hole");
        assert!(!p.contains(Point2::new(2.0, 0.0)), "on the exterior boundary");
        assert!(!p.contains(Point2::new(0.5, 0.0)), "on the hole boundary");
        assert!(p.covers(Point2::new(2.0, 0.0)));
        assert!((p.area() - 15.0).abs() < 1e-12);
    }

    #[test]
    fn intersection_cases() {
        let a = Polygon::new(square(0.0, 1.0));
        assert!(a.intersects(&Polygon::new(square(1.5, 1.0))), "overlap");
        assert!(a.intersects(&Polygon::new(square(2.0, 1.0))), "corner touch counts");
        assert!(!a.intersects(&Polygon::new(square(3.5, 1.0))), "apart");
        assert!(a.intersects(&Polygon::new(square(0.0, 0.2))), "contained");
        let holed = Polygon::with_holes(square(0.0, 5.0), vec![square(0.0, 2.0)]);
        assert!(!holed.intersects(&a), "inside the hole");
    }

    #[test]
    fn centroid_of_rectangle_with_hole() {
        let p = Polygon::with_holes(
            Polygon::rectangle(Point2::new(0.0, 0.0), Point2::new(4.0, 2.0)).exterior,
            vec![Polygon::rectangle(Point2::new(0.0, 0.0), Point2::new(1.0, 2.0)).exterior],
        );
        let c = p.centroid();
        assert!((c.x - 2.5).abs() < 1e-12 && (c.y - 1.0).abs() < 1e-12, "{c:?}");
    }
}
