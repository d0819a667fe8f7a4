//! `PDMPath`: a discrete (x, y, heading) path with navsim's progress, linear interpolation (scipy `interp1d`)
//! and shapely's `project` / `substring`, reproduced operation by operation so that PDM-Closed's proposal
//! states match the official ones.

use drivestack_scene::geom::{normalize_angle, unwrap_angles, Point2};

/// A proposal path (the centerline or a lateral offset of it).
#[derive(Debug, Clone)]
pub struct PdmPath {
    /// x, y and the unwrapped heading per vertex.
    xyh: Vec<[f64; 3]>,
    /// Cumulative distance per vertex (`calculate_progress`).
    progress: Vec<f64>,
    /// Segment lengths as GEOS measures them (`sqrt(dx² + dy²)`).
    seg_len: Vec<f64>,
}

impl PdmPath {
    /// A path from at least 2 `[x, y, heading]` vertices (the caller checks the count).
    pub fn new(points: &[[f64; 3]]) -> Self {
        let headings: Vec<f64> = points.iter().map(|p| p[2]).collect();
        let unwrapped = unwrap_angles(&headings);
        let xyh: Vec<[f64; 3]> = points.iter().zip(&unwrapped).map(|(p, &h)| [p[0], p[1], h]).collect();
        let seg_len: Vec<f64> = xyh
            .windows(2)
            .map(|w| {
                let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
                (dx * dx + dy * dy).sqrt()
            })
            .collect();
        let mut progress = Vec::with_capacity(xyh.len());
        let mut s = 0.0;
        progress.push(0.0);
        for l in &seg_len {
            s += l;
            progress.push(s);
        }
        Self { xyh, progress, seg_len }
    }

    /// Path length (last progress value).
    pub fn length(&self) -> f64 {
        self.progress.last().copied().unwrap_or(0.0)
    }

    /// Vertices as points.
    pub fn points(&self) -> impl Iterator<Item = Point2> + '_ {
        self.xyh.iter().map(|p| Point2::new(p[0], p[1]))
    }

    /// shapely `LineString.project` (GEOS `LengthIndexOfPoint`): the measure of the closest point, ties to the
    /// earliest segment.
    pub fn project(&self, p: Point2) -> f64 {
        let mut min_dist = f64::INFINITY;
        let mut measure = -1.0;
        let mut start = 0.0;
        for (i, w) in self.xyh.windows(2).enumerate() {
            let (a, b) = (Point2::new(w[0][0], w[0][1]), Point2::new(w[1][0], w[1][1]));
            let d = point_segment_distance(p, a, b);
            let len = self.seg_len[i];
            let f = projection_factor(p, a, b);
            let m = if f <= 0.0 {
                start
            } else if f <= 1.0 {
                start + f * len
            } else {
                start + len
            };
            if d < min_dist && m > -1.0 {
                measure = m;
                min_dist = d;
            }
            start += len;
        }
        measure
    }

    /// (x, y, heading) at distance `d` (`PDMPath.interpolate`): clipped to [1e-5, length], linear between
    /// vertices (searchsorted-left), heading re-wrapped with `atan2(sin, cos)`, NaN → 0.
    pub fn interpolate(&self, d: f64) -> [f64; 3] {
        let x = d.clamp(1e-5, self.length());
        let n = self.progress.len();
        let hi = self.progress.partition_point(|&v| v < x).clamp(1, n - 1);
        let lo = hi - 1;
        let (x_lo, x_hi) = (self.progress[lo], self.progress[hi]);
        let mut out = [0.0; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let (y_lo, y_hi) = (self.xyh[lo][c], self.xyh[hi][c]);
            *o = (y_hi - y_lo) / (x_hi - x_lo) * (x - x_lo) + y_lo;
        }
        out[2] = normalize_angle(out[2]);
        for o in out.iter_mut() {
            if o.is_nan() {
                *o = 0.0;
            }
        }
        out
    }

    /// `PDMPath.substring`: the vertices whose progress lies in [start, end] (both clipped to the path) when
    /// there are at least two, else shapely's exact substring between the two distances.
    pub fn substring(&self, start: f64, end: f64) -> Vec<Point2> {
        let len = self.length();
        let (s, e) = (start.clamp(0.0, len), end.clamp(0.0, len));
        let inside: Vec<Point2> = self
            .xyh
            .iter()
            .zip(&self.progress)
            .filter(|(_, &p)| s <= p && p <= e)
            .map(|(v, _)| Point2::new(v[0], v[1]))
            .collect();
        if inside.len() > 1 {
            return inside;
        }
        let at = |d: f64| {
            let i = self.progress.partition_point(|&v| v <= d).clamp(1, self.progress.len() - 1) - 1;
            let seg = self.seg_len[i];
            let t = if seg > 0.0 { (d - self.progress[i]) / seg } else { 0.0 };
            let (a, b) = (self.xyh[i], self.xyh[i + 1]);
            Point2::new(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)
        };
        let mut out = vec![at(s)];
        out.extend(inside);
        out.push(at(e));
        out.dedup();
        out
    }
}

/// GEOS `LineSegment::projectionFactor`.
fn projection_factor(p: Point2, a: Point2, b: Point2) -> f64 {
    if p == a {
        return 0.0;
    }
    if p == b {
        return 1.0;
    }
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len2 = dx * dx + dy * dy;
    ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2
}

fn dist(p: Point2, q: Point2) -> f64 {
    let (dx, dy) = (p.x - q.x, p.y - q.y);
    (dx * dx + dy * dy).sqrt()
}

/// GEOS `Distance::pointToSegment`.
pub fn point_segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    if a == b {
        return dist(p, a);
    }
    let len2 = (b.x - a.x) * (b.x - a.x) + (b.y - a.y) * (b.y - a.y);
    let r = ((p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y)) / len2;
    if r <= 0.0 {
        return dist(p, a);
    }
    if r >= 1.0 {
        return dist(p, b);
    }
    let s = ((a.y - p.y) * (b.x - a.x) - (a.x - p.x) * (b.y - a.y)) / len2;
    s.abs() * len2.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l_path() -> PdmPath {
        // (0,0) → (10,0) → (10,10), with a duplicated corner vertex as lane joins have.
        PdmPath::new(&[
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [10.0, 0.0, std::f64::consts::FRAC_PI_2],
            [10.0, 10.0, std::f64::consts::FRAC_PI_2],
        ])
    }

    #[test]
    fn interpolation_clips_and_skips_zero_length_segments() {
        let p = l_path();
        assert_eq!(p.length(), 20.0);
        assert_eq!(p.interpolate(-3.0), [1e-5, 0.0, 0.0]);
        assert_eq!(p.interpolate(5.0), [5.0, 0.0, 0.0]);
        // Exactly on the duplicated knot: searchsorted-left takes the segment before it.
        assert_eq!(p.interpolate(10.0), [10.0, 0.0, 0.0]);
        let q = p.interpolate(15.0);
        assert_eq!([q[0], q[1]], [10.0, 5.0]);
        assert!((q[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(p.interpolate(99.0)[1], 10.0);
    }

    #[test]
    fn projection_measures_like_geos() {
        let p = l_path();
        assert_eq!(p.project(Point2::new(3.0, -2.0)), 3.0);
        assert_eq!(p.project(Point2::new(12.0, 4.0)), 14.0);
        // Equidistant from both legs: the earlier segment wins.
        assert_eq!(p.project(Point2::new(11.0, -1.0)), 10.0);
        assert_eq!(p.project(Point2::new(-5.0, 0.0)), 0.0);
    }

    #[test]
    fn substring_keeps_vertices_or_interpolates() {
        let p = l_path();
        let s = p.substring(2.0, 30.0);
        assert_eq!(s, vec![Point2::new(10.0, 0.0), Point2::new(10.0, 0.0), Point2::new(10.0, 10.0)]);
        let s = p.substring(2.0, 4.0);
        assert_eq!(s, vec![Point2::new(2.0, 0.0), Point2::new(4.0, 0.0)]);
    }
}
