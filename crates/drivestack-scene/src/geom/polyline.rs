//! Polylines: arc length, interpolation, projection (station, lateral offset, heading) and offsetting.
//! Lane baselines, centerlines and routes are polylines.

use super::point::Point2;
use super::se2::Pose2;
use serde::{Deserialize, Serialize};

/// An open polyline with its cumulative arc length. Serialized as its list of `[x, y]` points.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "Vec<Point2>", into = "Vec<Point2>")]
pub struct Polyline {
    points: Vec<Point2>,
    stations: Vec<f64>,
}

/// The closest point of a polyline to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolylineProjection {
    /// Arc length from the first vertex to the closest point.
    pub station: f64,
    /// Signed distance, positive when the query lies left of the polyline's direction.
    pub lateral: f64,
    /// Heading of the segment that holds the closest point.
    pub heading: f64,
    /// Index of that segment (its first vertex).
    pub segment: usize,
    /// The closest point itself.
    pub point: Point2,
}

impl From<Vec<Point2>> for Polyline {
    fn from(p: Vec<Point2>) -> Self {
        Polyline::new(p)
    }
}
impl From<Polyline> for Vec<Point2> {
    fn from(p: Polyline) -> Self {
        p.points
    }
}

impl Polyline {
    pub fn new(points: Vec<Point2>) -> Self {
        let mut stations = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for i in 0..points.len() {
            if i > 0 {
                s += points[i].distance(points[i - 1]);
            }
            stations.push(s);
        }
        Self { points, stations }
    }
    pub fn points(&self) -> &[Point2] {
        &self.points
    }
    /// Cumulative arc length at each vertex.
    pub fn stations(&self) -> &[f64] {
        &self.stations
    }
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Total arc length.
    pub fn length(&self) -> f64 {
        self.stations.last().copied().unwrap_or(0.0)
    }
    pub fn first(&self) -> Option<Point2> {
        self.points.first().copied()
    }
    pub fn last(&self) -> Option<Point2> {
        self.points.last().copied()
    }

    fn segment_at(&self, s: f64) -> usize {
        let n = self.points.len();
        if n < 2 {
            return 0;
        }
        match self.stations.binary_search_by(|v| v.partial_cmp(&s).unwrap_or(std::cmp::Ordering::Less)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        }
    }

    /// Heading of the segment at arc length `s` (clamped to the polyline).
    pub fn heading_at(&self, s: f64) -> f64 {
        if self.points.len() < 2 {
            return 0.0;
        }
        let i = self.segment_at(s);
        (self.points[i + 1] - self.points[i]).angle()
    }

    /// The pose at arc length `s`, clamped to [0, length]; heading = direction of the segment holding it.
    pub fn interpolate(&self, s: f64) -> Pose2 {
        match self.points.len() {
            0 => Pose2::IDENTITY,
            1 => Pose2::new(self.points[0].x, self.points[0].y, 0.0),
            _ => {
                let s = s.clamp(0.0, self.length());
                let i = self.segment_at(s);
                let (a, b) = (self.points[i], self.points[i + 1]);
                let seg = self.stations[i + 1] - self.stations[i];
                let t = if seg > 0.0 { (s - self.stations[i]) / seg } else { 0.0 };
                let p = a.lerp(b, t);
                Pose2::new(p.x, p.y, (b - a).angle())
            }
        }
    }

    /// The closest point of the polyline to `p`; ties go to the earliest segment.
    pub fn project(&self, p: Point2) -> PolylineProjection {
        self.project_in(p, 0, self.points.len().saturating_sub(1))
    }

    /// Like [`Polyline::project`], restricted to segments `first..last` (vertex indices), for callers that
    /// track a position incrementally.
    pub fn project_in(&self, p: Point2, first: usize, last: usize) -> PolylineProjection {
        let n = self.points.len();
        if n < 2 {
            let q = self.points.first().copied().unwrap_or_default();
            return PolylineProjection { station: 0.0, lateral: 0.0, heading: 0.0, segment: 0, point: q };
        }
        let last = last.min(n - 1).max(1);
        let first = first.min(last - 1);
        let mut best = (f64::INFINITY, 0usize, 0.0f64);
        for i in first..last {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let d = b - a;
            let l2 = d.dot(d);
            let t = if l2 > 0.0 { ((p - a).dot(d) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let q = a + d * t;
            let dist2 = (p - q).dot(p - q);
            if dist2 < best.0 {
                best = (dist2, i, t);
            }
        }
        let (_, i, t) = best;
        let (a, b) = (self.points[i], self.points[i + 1]);
        let d = b - a;
        let q = a + d * t;
        let heading = d.angle();
        let lateral = if d.norm() > 0.0 { d.cross(p - a) / d.norm() } else { 0.0 };
        let station = self.stations[i] + t * (self.stations[i + 1] - self.stations[i]);
        PolylineProjection { station, lateral, heading, segment: i, point: q }
    }

    /// The polyline shifted sideways by `d` (positive = left), using the bisector normal at inner vertices.
    pub fn offset(&self, d: f64) -> Polyline {
        let n = self.points.len();
        if n < 2 {
            return self.clone();
        }
        let normal = |i: usize| {
            (self.points[i + 1] - self.points[i]).perp()
                * (1.0 / (self.points[i + 1] - self.points[i]).norm().max(1e-12))
        };
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let nrm = if i == 0 {
                normal(0)
            } else if i == n - 1 {
                normal(n - 2)
            } else {
                let a = normal(i - 1);
                let b = normal(i);
                let m = a + b;
                let cos_half = (m.norm() / 2.0).max(0.2);
                m * (1.0 / m.norm().max(1e-12)) * (1.0 / cos_half)
            };
            out.push(self.points[i] + nrm * d);
        }
        Polyline::new(out)
    }

    /// Resamples at (about) `step` metres, keeping both ends.
    pub fn resample(&self, step: f64) -> Polyline {
        let len = self.length();
        if self.points.len() < 2 || len <= 0.0 || step <= 0.0 {
            return self.clone();
        }
        let k = (len / step).ceil().max(1.0) as usize;
        Polyline::new((0..=k).map(|i| self.interpolate(len * i as f64 / k as f64).position()).collect())
    }

    /// The part between arc lengths `s0` and `s1` (clamped), with interpolated end points.
    pub fn slice(&self, s0: f64, s1: f64) -> Polyline {
        let (s0, s1) = (s0.clamp(0.0, self.length()), s1.clamp(0.0, self.length()));
        if self.points.len() < 2 || s1 <= s0 {
            return Polyline::new(vec![self.interpolate(s0).position()]);
        }
        let mut pts = vec![self.interpolate(s0).position()];
        for (p, &s) in self.points.iter().zip(&self.stations) {
            if s > s0 && s < s1 {
                pts.push(*p);
            }
        }
        pts.push(self.interpolate(s1).position());
        Polyline::new(pts)
    }

    /// This polyline followed by `other` (a duplicated joint vertex is dropped).
    pub fn concat(&self, other: &Polyline) -> Polyline {
        let mut pts = self.points.clone();
        for (i, p) in other.points.iter().enumerate() {
            if i == 0 && pts.last().is_some_and(|q| q.distance(*p) < 1e-9) {
                continue;
            }
            pts.push(*p);
        }
        Polyline::new(pts)
    }

    /// The polyline reversed.
    pub fn reversed(&self) -> Polyline {
        Polyline::new(self.points.iter().rev().copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_gives_station_lateral_heading() {
        let l = Polyline::new(vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0), Point2::new(10.0, 10.0)]);
        assert_eq!(l.length(), 20.0);
        let p = l.project(Point2::new(4.0, 1.5));
        assert!((p.station - 4.0).abs() < 1e-12 && (p.lateral - 1.5).abs() < 1e-12 && p.heading == 0.0);
        let q = l.project(Point2::new(11.0, 5.0));
        assert!((q.station - 15.0).abs() < 1e-12);
        assert!((q.lateral + 1.0).abs() < 1e-12, "right of the upward segment");
        let pose = l.interpolate(15.0);
        assert!((pose.y - 5.0).abs() < 1e-12 && (pose.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn offset_of_a_corner_keeps_distance() {
        let l = Polyline::new(vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0), Point2::new(10.0, 10.0)]);
        let o = l.offset(1.0);
        assert!(o.points()[1].distance(Point2::new(9.0, 1.0)) < 1e-12, "{:?}", o.points()[1]);
        let s = l.slice(5.0, 12.0);
        assert!((s.length() - 7.0).abs() < 1e-12);
    }
}
