//! The drawing context of one BEV view: the view canvas, the ego frame, culling bounds and the legend so far.

use super::layout::BevLayout;
use super::legend::LegendBuilder;
use super::style::BevStyle;
use crate::canvas::Canvas;
use drivestack_scene::{Point2, Polygon, Pose2};

pub(crate) struct Painter<'a> {
    pub canvas: Canvas,
    pub layout: &'a BevLayout,
    pub style: &'a BevStyle,
    pub legend: LegendBuilder,
    /// Global pose of the ego frame (the current rear axle).
    origin: Pose2,
    /// Global axis-aligned bounds of the view, for culling.
    lo: Point2,
    hi: Point2,
}

impl<'a> Painter<'a> {
    pub fn new(layout: &'a BevLayout, style: &'a BevStyle, origin: Pose2) -> Self {
        let e = layout.extent;
        let corners = [
            Point2::new(e.forward_m, e.left_m),
            Point2::new(e.forward_m, -e.right_m),
            Point2::new(-e.backward_m, e.left_m),
            Point2::new(-e.backward_m, -e.right_m),
        ];
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for c in corners {
            let g = origin.transform_point(c);
            lo = Point2::new(lo.x.min(g.x), lo.y.min(g.y));
            hi = Point2::new(hi.x.max(g.x), hi.y.max(g.y));
        }
        Self {
            canvas: Canvas::new(layout.view_width, layout.view_height, style.background),
            layout,
            style,
            legend: LegendBuilder::default(),
            origin,
            lo,
            hi,
        }
    }

    /// Whether global bounds `(lo, hi)` grown by `margin` metres overlap the view.
    pub fn visible(&self, lo: Point2, hi: Point2, margin: f64) -> bool {
        hi.x + margin >= self.lo.x
            && lo.x - margin <= self.hi.x
            && hi.y + margin >= self.lo.y
            && lo.y - margin <= self.hi.y
    }

    /// Whether a polygon's exterior bounds overlap the view.
    pub fn polygon_visible(&self, p: &Polygon) -> bool {
        if p.exterior.is_empty() {
            return false;
        }
        let (lo, hi) = p.bounds();
        self.visible(lo, hi, 0.0)
    }

    /// Whether any of `points` (global) lies within `margin` metres of the view bounds.
    pub fn points_visible(&self, points: &[Point2], margin: f64) -> bool {
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        !points.is_empty() && self.visible(lo, hi, margin)
    }

    /// A global point in view pixels.
    pub fn px(&self, global: Point2) -> Point2 {
        self.layout.to_view_px(self.origin.inverse_transform_point(global))
    }

    /// An ego-frame point in view pixels.
    pub fn px_local(&self, local: Point2) -> Point2 {
        self.layout.to_view_px(local)
    }

    /// Every ring of a global polygon in view pixels (exterior first).
    pub fn polygon_px(&self, p: &Polygon) -> Vec<Vec<Point2>> {
        std::iter::once(&p.exterior).chain(&p.holes).map(|r| r.iter().map(|&q| self.px(q)).collect()).collect()
    }

    /// Global points in view pixels.
    pub fn points_px(&self, pts: &[Point2]) -> Vec<Point2> {
        pts.iter().map(|&q| self.px(q)).collect()
    }

    /// A length in metres in pixels, at least `min_px`.
    pub fn width_px(&self, metres: f64, min_px: f64) -> f64 {
        (metres / self.layout.metres_per_pixel).max(min_px)
    }
}
