//! SE(2) poses.

use super::angle::normalize_angle;
use super::point::Point2;
use serde::{Deserialize, Serialize};

/// A planar pose (x, y, heading); as a transform it maps local coordinates into the parent frame.
/// Serialized as `[x, y, heading]`, the layout of NAVSIM's trajectory arrays.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "[f64; 3]", into = "[f64; 3]")]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

impl Pose2 {
    pub const IDENTITY: Pose2 = Pose2 { x: 0.0, y: 0.0, heading: 0.0 };

    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }
    pub fn position(self) -> Point2 {
        Point2::new(self.x, self.y)
    }
    /// Unit vector along the heading.
    pub fn direction(self) -> Point2 {
        Point2::from_angle(self.heading)
    }
    /// `self ∘ other`: `other` is expressed in `self`'s frame; the result is in `self`'s parent frame.
    /// The heading is wrapped to (−π, π].
    pub fn compose(self, other: Pose2) -> Pose2 {
        let p = self.transform_point(other.position());
        Pose2::new(p.x, p.y, normalize_angle(self.heading + other.heading))
    }
    /// The inverse transform.
    pub fn inverse(self) -> Pose2 {
        let (s, c) = self.heading.sin_cos();
        Pose2::new(-c * self.x - s * self.y, s * self.x - c * self.y, normalize_angle(-self.heading))
    }
    /// Maps a point from this pose's local frame to the parent frame.
    pub fn transform_point(self, p: Point2) -> Point2 {
        let (s, c) = self.heading.sin_cos();
        Point2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }
    /// Maps a parent-frame point into this pose's local frame.
    pub fn inverse_transform_point(self, p: Point2) -> Point2 {
        let (s, c) = self.heading.sin_cos();
        let d = p - self.position();
        Point2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }
    /// `other` (in the parent frame) expressed in this pose's local frame: `self⁻¹ ∘ other`.
    pub fn relative(self, other: Pose2) -> Pose2 {
        let p = self.inverse_transform_point(other.position());
        Pose2::new(p.x, p.y, normalize_angle(other.heading - self.heading))
    }
    /// The pose translated by `d` metres along its heading.
    pub fn advance(self, d: f64) -> Pose2 {
        let u = self.direction();
        Pose2::new(self.x + d * u.x, self.y + d * u.y, self.heading)
    }
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.heading.is_finite()
    }
}

impl From<[f64; 3]> for Pose2 {
    fn from(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }
}
impl From<Pose2> for [f64; 3] {
    fn from(p: Pose2) -> Self {
        [p.x, p.y, p.heading]
    }
}
