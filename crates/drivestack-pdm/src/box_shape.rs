//! Oriented boxes with their corners, axes and bounds computed once (agent boxes once per cache, the ego
//! footprint once per proposal step), and the separating-axis overlap test on them.
//!
//! Every value is computed by the same expressions as [`OrientedBox::corners`] and [`OrientedBox::intersects`]
//! (corner sums in the same order, projections by the same dot products), so results are those of the
//! geometry crate bit for bit; what is saved is the trigonometry and the corner arithmetic that
//! `OrientedBox::intersects` redoes for both boxes on every call.

use drivestack_scene::geom::{OrientedBox, Point2};

/// A box's corners (nuPlan order FL, RL, RR, FR), its two axes (heading direction and its perpendicular) and
/// its axis-aligned bounds (as [`crate::context::box_bounds`] gives them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxShape {
    pub corners: [Point2; 4],
    pub axes: [Point2; 2],
    pub lo: Point2,
    pub hi: Point2,
}

/// `OrientedBox::corners` of a box centred at `center` with unit heading vector `u`.
pub use drivestack_scene::geom::box_corners as corners_at;

/// Bounds of four corners, starting from the first (as `box_bounds`).
pub fn corner_bounds(c: &[Point2; 4]) -> (Point2, Point2) {
    let mut lo = c[0];
    let mut hi = c[0];
    for p in &c[1..] {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    (lo, hi)
}

use drivestack_scene::geom::project_corners as project;

impl BoxShape {
    pub fn new(b: &OrientedBox) -> Self {
        let u = b.center.direction();
        let corners = corners_at(b.center.position(), u, b.length, b.width);
        let (lo, hi) = corner_bounds(&corners);
        Self { corners, axes: [u, u.perp()], lo, hi }
    }

    /// The box `OrientedBox::new(center, length, width)` whose heading has the unit vector `u` (computed once
    /// by the caller, e.g. shared with the rear-axle → centre shift of a footprint).
    pub fn with_direction(center: Point2, u: Point2, length: f64, width: f64) -> Self {
        let corners = corners_at(center, u, length, width);
        let (lo, hi) = corner_bounds(&corners);
        Self { corners, axes: [u, u.perp()], lo, hi }
    }

    /// `OrientedBox::intersects` (touching counts), `self` as the receiver: its axes are tried first.
    pub fn intersects(&self, other: &BoxShape) -> bool {
        let axes = [self.axes[0], self.axes[1], other.axes[0], other.axes[1]];
        for ax in axes {
            let (a0, a1) = project(&self.corners, ax);
            let (b0, b1) = project(&other.corners, ax);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::lcg;
    use drivestack_scene::geom::Pose2;

    #[test]
    fn equals_the_geometry_crate_bit_for_bit() {
        let mut r = lcg(3);
        let mut hits = 0;
        for _ in 0..5000 {
            let mut rb = || {
                let pose = Pose2::new(664_000.0 + r() * 12.0, 3_997_000.0 + r() * 12.0, (r() - 0.5) * 7.0);
                OrientedBox::new(pose, 1.0 + r() * 5.0, 0.5 + r() * 2.0)
            };
            let (a, b) = (rb(), rb());
            let (sa, sb) = (BoxShape::new(&a), BoxShape::new(&b));
            assert_eq!(sa.corners, a.corners());
            assert_eq!(
                sa.corners.map(|p| (p.x.to_bits(), p.y.to_bits())),
                a.corners().map(|p| (p.x.to_bits(), p.y.to_bits()))
            );
            assert_eq!((sa.lo, sa.hi), crate::context::box_bounds(&a));
            assert_eq!(sa.intersects(&sb), a.intersects(&b));
            assert_eq!(sb.intersects(&sa), b.intersects(&a));
            hits += a.intersects(&b) as usize;
        }
        assert!(hits > 500 && hits < 4500, "both outcomes are exercised ({hits})");
        // Touching boxes count, as in the geometry crate.
        let a = OrientedBox::new(Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = OrientedBox::new(Pose2::new(4.0, 0.0, 0.0), 4.0, 2.0);
        assert!(BoxShape::new(&a).intersects(&BoxShape::new(&b)));
    }
}
