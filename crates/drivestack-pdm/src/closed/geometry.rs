//! The few shapely operations PDM-Closed's proposal generator needs beyond the scorer's: polygon–polygon
//! distance (`Polygon.distance`) and the driving corridor (`LineString.buffer(w / 2, cap_style=square)`).

use super::path::point_segment_distance;
use drivestack_scene::geom::{segments_intersect, Point2, Polygon};

/// Distance between two segments (0 when they touch or cross).
fn segment_distance(a: Point2, b: Point2, c: Point2, d: Point2) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

fn edges(r: &[Point2]) -> impl Iterator<Item = (Point2, Point2)> + '_ {
    (0..r.len()).map(move |i| (r[i], r[(i + 1) % r.len()]))
}

/// shapely `a.distance(b)` for two hole-free polygons: 0 when they intersect, else the smallest edge–edge
/// distance.
pub fn polygon_distance(a: &Polygon, b: &Polygon) -> f64 {
    if a.intersects(b) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for (p, q) in edges(&a.exterior) {
        for (r, s) in edges(&b.exterior) {
            best = best.min(segment_distance(p, q, r, s));
        }
    }
    best
}

/// shapely (GEOS) `Polygon.centroid` of a hole-free polygon: a triangle fan from the first vertex, which keeps
/// full precision at map (UTM) coordinates.
pub fn centroid(poly: &Polygon) -> Point2 {
    let r = &poly.exterior;
    let n = r.len();
    if n == 0 {
        return Point2::default();
    }
    let base = r[0];
    let signed: f64 = (0..n).map(|i| r[i].cross(r[(i + 1) % n])).sum();
    // GEOS counts a clockwise shell positive.
    let sign = if signed < 0.0 { 1.0 } else { -1.0 };
    let (mut cx, mut cy, mut area2) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p1, p2) = (r[i], r[(i + 1) % n]);
        let a2 = (p1.x - base.x) * (p2.y - base.y) - (p2.x - base.x) * (p1.y - base.y);
        cx += sign * a2 * (base.x + p1.x + p2.x);
        cy += sign * a2 * (base.y + p1.y + p2.y);
        area2 += sign * a2;
    }
    if area2 == 0.0 {
        let s = r.iter().fold(Point2::default(), |acc, &p| acc + p);
        return s * (1.0 / n as f64);
    }
    Point2::new(cx / 3.0 / area2, cy / 3.0 / area2)
}

/// A polyline buffered by `radius` with square caps and round joins: the set of points within `radius` of
/// the line, plus the two end squares. shapely approximates the round joins by 16 segments per quarter
/// circle; this exact form differs from it by at most `radius · (1 − cos(π / 32))` (≈ 5 mm for the ego's
/// half width) at the joins.
#[derive(Debug, Clone)]
pub struct Corridor {
    line: Vec<Point2>,
    radius: f64,
    caps: Vec<Polygon>,
    lo: Point2,
    hi: Point2,
}

impl Corridor {
    pub fn new(line: Vec<Point2>, radius: f64) -> Self {
        let mut caps = Vec::new();
        let n = line.len();
        let mut ends = Vec::new();
        if n >= 2 {
            ends.push((line[0], line[0] - line[1]));
            ends.push((line[n - 1], line[n - 1] - line[n - 2]));
        }
        for (e, dir) in ends {
            let len = dir.norm();
            if len > 0.0 {
                let u = dir * (1.0 / len);
                let v = u.perp();
                caps.push(Polygon::new(vec![
                    e + v * radius,
                    e + v * radius + u * radius,
                    e - v * radius + u * radius,
                    e - v * radius,
                ]));
            }
        }
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in &line {
            lo = Point2::new(lo.x.min(p.x - radius * 2.0), lo.y.min(p.y - radius * 2.0));
            hi = Point2::new(hi.x.max(p.x + radius * 2.0), hi.y.max(p.y + radius * 2.0));
        }
        Self { line, radius, caps, lo, hi }
    }

    /// Whether `poly` shares a point with the corridor.
    pub fn intersects(&self, poly: &Polygon) -> bool {
        let (plo, phi) = poly.bounds();
        if phi.x < self.lo.x || self.hi.x < plo.x || phi.y < self.lo.y || self.hi.y < plo.y {
            return false;
        }
        if self.caps.iter().any(|c| c.intersects(poly)) {
            return true;
        }
        if self.line.iter().any(|&p| poly.covers(p)) {
            return true;
        }
        let ext = &poly.exterior;
        match self.line.len() {
            0 => false,
            1 => edges(ext).any(|(r, s)| point_segment_distance(self.line[0], r, s) <= self.radius),
            _ => {
                self.line.windows(2).any(|w| edges(ext).any(|(r, s)| segment_distance(w[0], w[1], r, s) <= self.radius))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(cx: f64, cy: f64, h: f64) -> Polygon {
        Polygon::new(vec![
            Point2::new(cx - h, cy - h),
            Point2::new(cx + h, cy - h),
            Point2::new(cx + h, cy + h),
            Point2::new(cx - h, cy + h),
        ])
    }

    #[test]
    fn polygon_distance_is_edge_gap() {
        assert_eq!(polygon_distance(&square(0.0, 0.0, 1.0), &square(5.0, 0.0, 1.0)), 3.0);
        assert_eq!(polygon_distance(&square(0.0, 0.0, 1.0), &square(1.5, 0.0, 1.0)), 0.0);
        let d = polygon_distance(&square(0.0, 0.0, 1.0), &square(4.0, 4.0, 1.0));
        assert!((d - 2.0 * 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn centroid_is_precise_at_utm_coordinates() {
        let c = centroid(&square(331_000.25, 4_691_000.75, 1.0));
        assert!((c.x - 331_000.25).abs() < 1e-9 && (c.y - 4_691_000.75).abs() < 1e-9, "{c:?}");
    }

    #[test]
    fn corridor_has_square_caps() {
        let c = Corridor::new(vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0)], 1.0);
        assert!(c.intersects(&square(5.0, 1.05, 0.1)));
        assert!(!c.intersects(&square(5.0, 1.2, 0.1)));
        // Beyond the end: inside the square cap's corner, outside a round cap.
        assert!(c.intersects(&square(10.95, 0.95, 0.04)));
        assert!(!c.intersects(&square(11.2, 0.0, 0.1)));
    }
}
