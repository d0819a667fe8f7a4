//! Discs, rings, arrows and oriented-box helpers.

use super::{Canvas, FillRule};
use crate::color::Color;
use drivestack_scene::Point2;

/// A circle of radius `r` around `c` as a polygon ring with positive orientation, fine enough that its
/// chords stay within 0.05 px of the circle (8 to 512 vertices).
pub fn circle_ring(c: Point2, r: f64) -> Vec<Point2> {
    let r = r.abs();
    // Sagitta r(1 − cos(π/n)) ≤ 0.05 px  ⇔  n ≥ π / acos(1 − 0.05 / r).
    let n = if r <= 0.05 { 8 } else { (std::f64::consts::PI / (1.0 - 0.05 / r).acos()).ceil() as usize };
    let n = n.clamp(8, 512);
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            Point2::new(c.x + r * t.cos(), c.y + r * t.sin())
        })
        .collect()
}

/// Twice the signed area (positive for the orientation of [`circle_ring`]).
fn signed_area2(r: &[Point2]) -> f64 {
    let n = r.len();
    (0..n).map(|i| r[i].cross(r[(i + 1) % n])).sum()
}

/// Reverses a ring whose signed area is negative, so that non-zero unions of rings never cancel.
pub(crate) fn positive_orientation(r: &mut [Point2]) {
    if signed_area2(r) < 0.0 {
        r.reverse();
    }
}

impl Canvas {
    /// A filled disc.
    pub fn fill_circle(&mut self, center: Point2, radius: f64, color: Color) {
        if radius > 0.0 && center.is_finite() && self.touches(center, radius) {
            self.fill_rings(&[circle_ring(center, radius)], FillRule::EvenOdd, color);
        }
    }

    /// A circle outline `width` pixels wide, centred on the radius.
    pub fn stroke_circle(&mut self, center: Point2, radius: f64, width: f64, color: Color) {
        if !(radius > 0.0 && width > 0.0 && center.is_finite() && self.touches(center, radius + width)) {
            return;
        }
        let outer = circle_ring(center, radius + width / 2.0);
        let inner = circle_ring(center, (radius - width / 2.0).max(0.0));
        self.fill_rings(&[outer, inner], FillRule::EvenOdd, color);
    }

    /// An arrow from `from` to `to`: a shaft `width` wide and a triangular head `head_length` long and
    /// `head_width` wide whose tip is at `to`. A head longer than the arrow shrinks to the arrow's length.
    pub fn arrow(&mut self, from: Point2, to: Point2, width: f64, head_length: f64, head_width: f64, color: Color) {
        let d = to - from;
        let len = d.norm();
        if len.is_nan() || len <= 1e-9 || !from.is_finite() || !to.is_finite() {
            return;
        }
        let u = d * (1.0 / len);
        let head = head_length.clamp(0.0, len);
        let base = to - u * head;
        let v = u.perp();
        let mut rings: Vec<Vec<Point2>> = Vec::new();
        let hw = width / 2.0;
        if len - head > 1e-9 && hw > 0.0 {
            rings.push(vec![from + v * hw, from - v * hw, base - v * hw, base + v * hw]);
        }
        if head > 0.0 {
            rings.push(vec![to, base + v * (head_width / 2.0), base - v * (head_width / 2.0)]);
        }
        for r in &mut rings {
            positive_orientation(r);
        }
        self.fill_rings(&rings, FillRule::NonZero, color);
    }

    /// Whether the disc `(c, r)` may touch the canvas.
    fn touches(&self, c: Point2, r: f64) -> bool {
        c.x + r >= 0.0 && c.y + r >= 0.0 && c.x - r <= self.width() as f64 && c.y - r <= self.height() as f64
    }
}
