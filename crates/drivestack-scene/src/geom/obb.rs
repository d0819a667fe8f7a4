//! Oriented bounding boxes (agents and the ego footprint).

use super::point::Point2;
use super::polygon::Polygon;
use super::se2::Pose2;
use serde::{Deserialize, Serialize};

/// A box centred at `center` (its geometric centre, not a rear axle) with `length` along the heading and
/// `width` across it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    pub center: Pose2,
    pub length: f64,
    pub width: f64,
}

impl OrientedBox {
    pub fn new(center: Pose2, length: f64, width: f64) -> Self {
        Self { center, length, width }
    }

    /// Corners in nuPlan's order: front-left, rear-left, rear-right, front-right.
    pub fn corners(&self) -> [Point2; 4] {
        box_corners(self.center.position(), self.center.direction(), self.length, self.width)
    }

    /// The box as a polygon ring `[FL, RL, RR, FR]`.
    pub fn polygon(&self) -> Polygon {
        Polygon::new(self.corners().to_vec())
    }

    /// Front-bumper segment (FL, FR).
    pub fn front_edge(&self) -> (Point2, Point2) {
        let c = self.corners();
        (c[0], c[3])
    }

    /// Strict containment of a point.
    pub fn contains(&self, p: Point2) -> bool {
        let l = self.center.inverse_transform_point(p);
        l.x.abs() < self.length / 2.0 && l.y.abs() < self.width / 2.0
    }

    /// Whether two boxes share at least one point (touching counts, as shapely's `intersects`), by the
    /// separating-axis theorem.
    pub fn intersects(&self, other: &OrientedBox) -> bool {
        let ca = self.corners();
        let cb = other.corners();
        let axes = [
            self.center.direction(),
            self.center.direction().perp(),
            other.center.direction(),
            other.center.direction().perp(),
        ];
        for ax in axes {
            let (a0, a1) = project_corners(&ca, ax);
            let (b0, b1) = project_corners(&cb, ax);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
        true
    }

    /// Radius of the circle around the centre that holds the box.
    pub fn radius(&self) -> f64 {
        (self.length / 2.0).hypot(self.width / 2.0)
    }

    /// The box grown by `margin` on every side.
    pub fn inflated(&self, margin: f64) -> OrientedBox {
        OrientedBox::new(self.center, self.length + 2.0 * margin, self.width + 2.0 * margin)
    }
}

/// Corners (FL, RL, RR, FR) of a box centred at `center` whose heading has the unit vector `u`; callers that
/// already hold `u` (the scorer's per-step footprints) skip the trigonometry.
pub fn box_corners(center: Point2, u: Point2, length: f64, width: f64) -> [Point2; 4] {
    let v = u.perp();
    let (hl, hw) = (length / 2.0, width / 2.0);
    [center + u * hl + v * hw, center - u * hl + v * hw, center - u * hl - v * hw, center + u * hl - v * hw]
}

/// The interval of four corners projected on an axis (the separating-axis test's building block).
pub fn project_corners(c: &[Point2; 4], ax: Point2) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in c {
        let d = p.dot(ax);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_order_is_nuplans() {
        let b = OrientedBox::new(Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let c = b.corners();
        assert_eq!(c[0], Point2::new(2.0, 1.0));
        assert_eq!(c[1], Point2::new(-2.0, 1.0));
        assert_eq!(c[2], Point2::new(-2.0, -1.0));
        assert_eq!(c[3], Point2::new(2.0, -1.0));
    }

    #[test]
    fn rotated_boxes_separate_on_their_own_axes() {
        let a = OrientedBox::new(Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = OrientedBox::new(Pose2::new(3.2, 2.2, std::f64::consts::FRAC_PI_4), 4.0, 0.5);
        let overlap_by_polygons = a.polygon().intersects(&b.polygon());
        assert_eq!(a.intersects(&b), overlap_by_polygons);
        let far = OrientedBox::new(Pose2::new(10.0, 0.0, 1.0), 4.0, 2.0);
        assert!(!a.intersects(&far));
        let touching = OrientedBox::new(Pose2::new(4.0, 0.0, 0.0), 4.0, 2.0);
        assert!(a.intersects(&touching));
    }
}
