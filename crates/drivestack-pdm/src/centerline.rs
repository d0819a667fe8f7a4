//! The route centerline (`PDMPath`) with a coarse chunk index, so EP's projection and LK's distance test do
//! not scan every segment of a long centerline. Results equal a full scan over the whole polyline (closest
//! point, ties to the earliest segment).

use drivestack_scene::geom::{Point2, Polyline};

/// Segments per chunk.
const CHUNK: usize = 16;

#[derive(Debug, Clone)]
struct Chunk {
    /// The chunk's vertices (it shares its first vertex with the previous chunk's last).
    line: Polyline,
    /// Arc length of the chunk's first vertex along the whole centerline.
    start_station: f64,
    lo: Point2,
    hi: Point2,
}

/// A centerline polyline split into chunks with bounding boxes.
#[derive(Debug, Clone)]
pub struct Centerline {
    chunks: Vec<Chunk>,
}

fn box_distance(p: Point2, lo: Point2, hi: Point2) -> f64 {
    let dx = (lo.x - p.x).max(0.0).max(p.x - hi.x);
    let dy = (lo.y - p.y).max(0.0).max(p.y - hi.y);
    dx.hypot(dy)
}

impl Centerline {
    /// Splits `points` (at least 2, validated by the cache) into chunks.
    pub fn new(points: Vec<Point2>) -> Self {
        let full = Polyline::new(points);
        let pts = full.points();
        let mut chunks = Vec::new();
        let mut start = 0usize;
        while start + 1 < pts.len() {
            let end = (start + CHUNK).min(pts.len() - 1);
            let sub = pts[start..=end].to_vec();
            let mut lo = sub[0];
            let mut hi = sub[0];
            for p in &sub {
                lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
                hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
            }
            chunks.push(Chunk { line: Polyline::new(sub), start_station: full.stations()[start], lo, hi });
            start = end;
        }
        Self { chunks }
    }

    /// Arc length of the closest point (shapely `project`), ties to the earliest segment.
    pub fn project(&self, p: Point2) -> f64 {
        let mut best = (f64::INFINITY, 0.0);
        for c in &self.chunks {
            if box_distance(p, c.lo, c.hi) > best.0 {
                continue;
            }
            let pr = c.line.project(p);
            let d = pr.point.distance(p);
            if d < best.0 {
                best = (d, c.start_station + pr.station);
            }
        }
        best.1
    }

    /// Whether the distance from `p` to the centerline exceeds `limit` (LK's deviation test).
    pub fn farther_than(&self, p: Point2, limit: f64) -> bool {
        for c in &self.chunks {
            if box_distance(p, c.lo, c.hi) > limit {
                continue;
            }
            if c.line.project(p).point.distance(p) <= limit {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunked_projection_equals_a_full_scan() {
        let pts: Vec<Point2> = (0..200).map(|i| Point2::new(i as f64 * 0.7, (i as f64 * 0.05).sin() * 10.0)).collect();
        let full = Polyline::new(pts.clone());
        let c = Centerline::new(pts);
        for k in 0..300 {
            let q = Point2::new(k as f64 * 0.5 - 5.0, ((k * 7) % 23) as f64 - 11.0);
            let f = full.project(q);
            assert!((c.project(q) - f.station).abs() < 1e-9, "{k}");
            let d = f.point.distance(q);
            assert_eq!(c.farther_than(q, 0.5), d > 0.5);
            assert!(!c.farther_than(q, d + 1e-9));
        }
    }
}
