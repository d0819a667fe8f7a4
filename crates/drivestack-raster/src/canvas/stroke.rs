//! Thick polylines (round joins, butt ends), closed outlines and dashed polylines.
//!
//! A stroke is the union of one quad per segment and one disc per inner vertex, filled in a single non-zero pass
//! so that overlaps at joins blend once.

use super::shapes::{circle_ring, positive_orientation};
use super::{Canvas, FillRule};
use crate::color::Color;
use drivestack_scene::Point2;

impl Canvas {
    /// Draws the open polyline `points` `width` pixels wide with round joins and butt ends.
    pub fn stroke_polyline(&mut self, points: &[Point2], width: f64, color: Color) {
        let rings = self.stroke_rings(points, width, false);
        self.fill_rings(&rings, FillRule::NonZero, color);
    }

    /// Draws the closed outline of a ring (the last vertex joins the first).
    pub fn stroke_ring(&mut self, points: &[Point2], width: f64, color: Color) {
        let rings = self.stroke_rings(points, width, true);
        self.fill_rings(&rings, FillRule::NonZero, color);
    }

    /// Draws `points` as dashes of `dash` pixels separated by gaps of `gap` pixels, starting with a dash.
    /// A non-positive `gap` or `dash` draws a solid line.
    pub fn stroke_dashed(&mut self, points: &[Point2], width: f64, dash: f64, gap: f64, color: Color) {
        if !(dash > 0.0 && gap > 0.0) {
            return self.stroke_polyline(points, width, color);
        }
        let mut rings = Vec::new();
        for piece in dash_pieces(points, dash, gap) {
            rings.extend(self.stroke_rings(&piece, width, false));
        }
        self.fill_rings(&rings, FillRule::NonZero, color);
    }

    /// The rings whose non-zero union is the stroke; segments and joins entirely off the canvas are left out.
    fn stroke_rings(&self, points: &[Point2], width: f64, closed: bool) -> Vec<Vec<Point2>> {
        let hw = width / 2.0;
        let mut rings = Vec::new();
        if hw.is_nan() || hw <= 0.0 {
            return rings;
        }
        let pts: Vec<Point2> = points.iter().copied().filter(|p| p.is_finite()).collect();
        let n = pts.len();
        if n < 2 {
            return rings;
        }
        let (w, h) = (self.width() as f64, self.height() as f64);
        let visible = |a: Point2, b: Point2| {
            a.x.max(b.x) + hw >= 0.0 && a.x.min(b.x) - hw <= w && a.y.max(b.y) + hw >= 0.0 && a.y.min(b.y) - hw <= h
        };
        let segments = if closed { n } else { n - 1 };
        for i in 0..segments {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            let d = b - a;
            let len = d.norm();
            if len <= 1e-12 || !visible(a, b) {
                continue;
            }
            let nrm = d.perp() * (hw / len);
            rings.push(vec![a + nrm, a - nrm, b - nrm, b + nrm]);
        }
        let joins: Box<dyn Iterator<Item = usize>> = if closed { Box::new(0..n) } else { Box::new(1..n - 1) };
        for i in joins {
            if visible(pts[i], pts[i]) {
                rings.push(circle_ring(pts[i], hw));
            }
        }
        for r in &mut rings {
            positive_orientation(r);
        }
        rings
    }
}

/// Cuts a polyline into dashes: pieces of arc length `dash` every `dash + gap` along it, starting with a dash at
/// the first vertex. Each piece keeps the polyline's inner vertices, so dashes bend with it.
pub fn dash_pieces(points: &[Point2], dash: f64, gap: f64) -> Vec<Vec<Point2>> {
    let mut pieces = Vec::new();
    if !(dash > 0.0 && gap >= 0.0) || points.len() < 2 {
        return pieces;
    }
    let period = dash + gap;
    let mut current: Vec<Point2> = Vec::new();
    // Arc length at the start of the current segment.
    let mut s0 = 0.0;
    for seg in points.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        if !a.is_finite() || !b.is_finite() {
            continue;
        }
        let len = a.distance(b);
        if len <= 0.0 {
            continue;
        }
        let s1 = s0 + len;
        let at = |s: f64| a.lerp(b, (s - s0) / len);
        let mut s = s0;
        while s < s1 {
            let phase = s.rem_euclid(period);
            if phase < dash && dash - phase > 1e-9 {
                // Inside a dash: extend it to the dash end or the segment end.
                let dash_end = s - phase + dash;
                let end = dash_end.min(s1);
                if current.is_empty() {
                    current.push(at(s));
                }
                current.push(at(end));
                if dash_end <= s1 + 1e-12 {
                    // The dash ends in this segment; otherwise it goes on into the next one.
                    pieces.push(std::mem::take(&mut current));
                }
                s = end;
            } else {
                if !current.is_empty() {
                    pieces.push(std::mem::take(&mut current));
                }
                s = s - phase + period;
            }
        }
        s0 = s1;
    }
    if current.len() >= 2 {
        pieces.push(current);
    }
    pieces.retain(|p| p.len() >= 2);
    pieces
}
