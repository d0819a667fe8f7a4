//! Analytic reference paths made of straight pieces and circular arcs.
//!
//! Every road, arm and lane connector is described by a start pose and a list of [`Seg`]s. Points at any
//! station and lateral offset are computed in closed form, so lanes that share a boundary share it bit for bit
//! and arcs stay round at any offset.

use drivestack_scene::{Point2, Pose2};

/// One piece of a reference path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Seg {
    /// A straight piece of the given length.
    Straight(f64),
    /// A circular arc: `length` along the reference, signed `curvature` (1/radius, positive = turning left).
    Arc { length: f64, curvature: f64 },
}

impl Seg {
    fn length(self) -> f64 {
        match self {
            Seg::Straight(l) => l,
            Seg::Arc { length, .. } => length,
        }
    }
    fn curvature(self) -> f64 {
        match self {
            Seg::Straight(_) => 0.0,
            Seg::Arc { curvature, .. } => curvature,
        }
    }
}

/// A path: start pose plus pieces, with the station and pose at the start of every piece.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RefPath {
    segs: Vec<Seg>,
    /// (station, pose) at the start of each piece.
    starts: Vec<(f64, Pose2)>,
    length: f64,
}

fn advance(p: Pose2, seg: Seg, u: f64) -> Pose2 {
    let k = seg.curvature();
    if k.abs() < 1e-12 {
        let d = Point2::from_angle(p.heading);
        return Pose2::new(p.x + d.x * u, p.y + d.y * u, p.heading);
    }
    let h = p.heading + k * u;
    Pose2::new(p.x + (h.sin() - p.heading.sin()) / k, p.y - (h.cos() - p.heading.cos()) / k, h)
}

impl RefPath {
    /// A path from `start` through `segs` (pieces of non-positive length are dropped).
    pub(crate) fn new(start: Pose2, segs: impl IntoIterator<Item = Seg>) -> Self {
        let segs: Vec<Seg> = segs.into_iter().filter(|s| s.length() > 1e-9).collect();
        let mut starts = Vec::with_capacity(segs.len());
        let (mut s, mut p) = (0.0, start);
        for &seg in &segs {
            starts.push((s, p));
            p = advance(p, seg, seg.length());
            s += seg.length();
        }
        if segs.is_empty() {
            starts.push((0.0, start));
        }
        Self { segs, starts, length: s }
    }

    pub(crate) fn length(&self) -> f64 {
        self.length
    }

    fn seg_index(&self, s: f64) -> usize {
        match self.starts.iter().rposition(|&(s0, _)| s0 <= s) {
            Some(i) => i.min(self.segs.len().saturating_sub(1)),
            None => 0,
        }
    }

    /// The reference pose at station `s` (clamped to the path); the heading is not wrapped.
    pub(crate) fn pose_at(&self, s: f64) -> Pose2 {
        let s = s.clamp(0.0, self.length);
        if self.segs.is_empty() {
            return self.starts[0].1;
        }
        let i = self.seg_index(s);
        let (s0, p0) = self.starts[i];
        advance(p0, self.segs[i], s - s0)
    }

    /// The point at station `s`, `d` metres to the left of the reference.
    pub(crate) fn point(&self, s: f64, d: f64) -> Point2 {
        let p = self.pose_at(s);
        p.position() + Point2::from_angle(p.heading).perp() * d
    }

    /// Stations on `[s0, s1]` such that every offset line within `|d| <= dmax` has vertices at most `step`
    /// apart; piece boundaries are included so arcs and straights meet at a vertex.
    pub(crate) fn grid(&self, s0: f64, s1: f64, dmax: f64, step: f64) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, &seg) in self.segs.iter().enumerate() {
            let a = self.starts[i].0;
            let b = a + seg.length();
            let (lo, hi) = (a.max(s0), b.min(s1));
            if hi - lo < 1e-9 {
                continue;
            }
            let stretch = 1.0 + seg.curvature().abs() * dmax;
            let n = ((hi - lo) * stretch / step).ceil().max(1.0) as usize;
            for j in 0..n {
                out.push(lo + (hi - lo) * j as f64 / n as f64);
            }
        }
        out.push(s1);
        if out.len() == 1 {
            out.insert(0, s0);
        }
        out
    }

    /// The offset line at lateral `d` sampled on `grid`.
    pub(crate) fn line(&self, grid: &[f64], d: f64) -> Vec<Point2> {
        grid.iter().map(|&s| self.point(s, d)).collect()
    }
}

/// A path sampled at (about) even arc-length steps, with the heading at every vertex, from which offset lines
/// are taken along the exact normals.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Sampled {
    pub pts: Vec<Point2>,
    pub headings: Vec<f64>,
}

impl Sampled {
    /// A reference path sampled on its grid (offsets within `dmax` keep vertices at most `step` apart).
    pub(crate) fn from_ref(path: &RefPath, step: f64, dmax: f64) -> Self {
        let grid = path.grid(0.0, path.length(), dmax, step);
        let poses: Vec<Pose2> = grid.iter().map(|&s| path.pose_at(s)).collect();
        Self { pts: poses.iter().map(|p| p.position()).collect(), headings: poses.iter().map(|p| p.heading).collect() }
    }

    /// A cubic Bézier from `start` (position and heading) to `end` with heading `end_heading`; the inner control
    /// points lie `a` ahead of the start and `b` behind the end along the end headings. Sampled at even
    /// arc-length steps, fine enough that offsets within `dmax` keep vertices at most `step` apart.
    pub(crate) fn bezier(start: Pose2, end: Point2, end_heading: f64, a: f64, b: f64, step: f64, dmax: f64) -> Self {
        let p0 = start.position();
        let p1 = p0 + Point2::from_angle(start.heading) * a;
        let p2 = end - Point2::from_angle(end_heading) * b;
        let p3 = end;
        let at = |t: f64| {
            let u = 1.0 - t;
            p0 * (u * u * u) + p1 * (3.0 * u * u * t) + p2 * (3.0 * u * t * t) + p3 * (t * t * t)
        };
        let d1 = |t: f64| {
            let u = 1.0 - t;
            (p1 - p0) * (3.0 * u * u) + (p2 - p1) * (6.0 * u * t) + (p3 - p2) * (3.0 * t * t)
        };
        let d2 = |t: f64| (p2 - p1 * 2.0 + p0) * (6.0 * (1.0 - t)) + (p3 - p2 * 2.0 + p1) * (6.0 * t);
        const N: usize = 512;
        let mut table = Vec::with_capacity(N + 1);
        let (mut len, mut kmax) = (0.0, 0.0f64);
        let mut prev = p0;
        for i in 0..=N {
            let t = i as f64 / N as f64;
            let q = at(t);
            len += q.distance(prev);
            prev = q;
            table.push(len);
            let v = d1(t);
            kmax = kmax.max(v.cross(d2(t)).abs() / v.norm().powi(3).max(1e-12));
        }
        let n = (len * (1.0 + kmax * dmax) / step).ceil().max(1.0) as usize;
        let mut pts = Vec::with_capacity(n + 1);
        let mut headings = Vec::with_capacity(n + 1);
        let mut j = 0;
        for k in 0..=n {
            let target = len * k as f64 / n as f64;
            while j + 1 < N && table[j + 1] < target {
                j += 1;
            }
            let seg = (table[j + 1] - table[j]).max(1e-12);
            let t = ((j as f64 + ((target - table[j]) / seg).clamp(0.0, 1.0)) / N as f64).clamp(0.0, 1.0);
            pts.push(at(t));
            headings.push(d1(t).angle());
        }
        // Exact end headings (the derivative directions at t = 0 and 1 are the given headings).
        headings[0] = start.heading;
        headings[n] = end_heading;
        Self { pts, headings }
    }

    /// The line `d` metres to the left.
    pub(crate) fn line(&self, d: f64) -> Vec<Point2> {
        self.pts.iter().zip(&self.headings).map(|(&p, &h)| p + Point2::from_angle(h).perp() * d).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn quarter_arc_ends_where_geometry_says() {
        let p = RefPath::new(
            Pose2::new(0.0, 0.0, 0.0),
            [Seg::Straight(5.0), Seg::Arc { length: 10.0 * FRAC_PI_2, curvature: 0.1 }, Seg::Straight(2.0)],
        );
        let e = p.pose_at(p.length());
        assert!((e.x - 15.0).abs() < 1e-9 && (e.y - 12.0).abs() < 1e-9, "{e:?}");
        assert!((e.heading - FRAC_PI_2).abs() < 1e-12);
        // Offsets of an arc are arcs: the inner edge 2 m left has radius 8 about (5, 10).
        let q = p.point(5.0 + 10.0 * FRAC_PI_2 / 2.0, 2.0);
        assert!((q.distance(Point2::new(5.0, 10.0)) - 8.0).abs() < 1e-9);
        let g = p.grid(0.0, p.length(), 2.0, 1.0);
        let pts = p.line(&g, -2.0);
        let max_gap = pts.windows(2).map(|w| w[0].distance(w[1])).fold(0.0, f64::max);
        assert!(max_gap <= 1.0 + 1e-9, "{max_gap}");
        assert!(g.contains(&5.0), "piece boundary is a vertex");
    }

    #[test]
    fn bezier_samples_evenly_and_keeps_end_tangents() {
        let b = Sampled::bezier(Pose2::new(0.0, 0.0, 0.0), Point2::new(10.0, 10.0), FRAC_PI_2, 7.0, 7.0, 1.0, 1.5);
        assert_eq!(b.pts[0], Point2::new(0.0, 0.0));
        assert!(b.pts.last().expect("end").distance(Point2::new(10.0, 10.0)) < 1e-12);
        let gaps: Vec<f64> = b.pts.windows(2).map(|w| w[0].distance(w[1])).collect();
        let (lo, hi) = gaps.iter().fold((f64::MAX, 0.0f64), |(lo, hi), &g| (lo.min(g), hi.max(g)));
        assert!(hi <= 1.0 && hi - lo < 0.01, "{lo} {hi}");
        let outer = b.line(-1.5);
        assert!(outer.windows(2).all(|w| w[0].distance(w[1]) <= 1.0 + 1e-3));
        assert!((outer[0].y + 1.5).abs() < 1e-12, "offset along the exact start normal");
    }
}
