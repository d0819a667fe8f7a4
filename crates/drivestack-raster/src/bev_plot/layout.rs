//! Where the view, header and legend sit in a BEV plot, and the map from ego-frame metres to pixels.

use super::options::{BevExtent, BevPlotOptions};
use crate::text::GLYPH_SIZE;
use drivestack_scene::Point2;

/// Largest view side in pixels; larger requests are clamped (a typo in the resolution must not allocate
/// gigabytes).
pub const MAX_VIEW_PX: u32 = 8192;

/// Largest text scale; larger requests are clamped.
pub const MAX_TEXT_SCALE: u32 = 8;

/// Lines of text in the header.
pub(crate) const HEADER_LINES: u32 = 2;

/// The geometry of a BEV plot: a header band on top, the view below it on the left, the legend panel right of
/// the view. Ego-frame x (forward) points up in the image and y (left) points left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevLayout {
    /// The (sanitized) extent shown.
    pub extent: BevExtent,
    pub metres_per_pixel: f64,
    pub view_width: u32,
    pub view_height: u32,
    pub header_height: u32,
    pub legend_width: u32,
    /// The text scale of header and legend, within 1..=[`MAX_TEXT_SCALE`].
    pub text_scale: u32,
    /// Size of the whole image.
    pub width: u32,
    pub height: u32,
}

impl BevLayout {
    /// The layout of `opts`. Non-finite or non-positive resolutions fall back to 0.1 m/px, negative or
    /// non-finite extents to 0, the text scale to 1..=[`MAX_TEXT_SCALE`], the legend width to at most
    /// [`MAX_VIEW_PX`]; a view that would exceed [`MAX_VIEW_PX`] pixels gets a coarser resolution, and
    /// each side is at least 1 pixel.
    pub fn new(opts: &BevPlotOptions) -> Self {
        let res =
            if opts.metres_per_pixel.is_finite() && opts.metres_per_pixel > 0.0 { opts.metres_per_pixel } else { 0.1 };
        let clean = |v: f64| if v.is_finite() && v > 0.0 { v } else { 0.0 };
        let e = opts.extent;
        let extent = BevExtent {
            forward_m: clean(e.forward_m),
            backward_m: clean(e.backward_m),
            left_m: clean(e.left_m),
            right_m: clean(e.right_m),
        };
        // A view larger than MAX_VIEW_PX keeps its extent and gets a coarser resolution.
        let longest = (extent.left_m + extent.right_m).max(extent.forward_m + extent.backward_m);
        let res = res.max(longest / MAX_VIEW_PX as f64);
        let side = |m: f64| ((m / res).round().clamp(1.0, MAX_VIEW_PX as f64)) as u32;
        let view_width = side(extent.left_m + extent.right_m);
        let view_height = side(extent.forward_m + extent.backward_m);
        let scale = opts.text_scale.clamp(1, MAX_TEXT_SCALE);
        let header_height = if opts.header { HEADER_LINES * (GLYPH_SIZE * scale + 4 * scale) + 6 * scale } else { 0 };
        let legend_width = if opts.legend { opts.legend_width_px.min(MAX_VIEW_PX) } else { 0 };
        Self {
            extent,
            metres_per_pixel: res,
            view_width,
            view_height,
            header_height,
            legend_width,
            text_scale: scale,
            width: view_width + legend_width,
            height: view_height + header_height,
        }
    }

    /// An ego-frame point in view pixel coordinates (the view's top-left corner is (0, 0)).
    pub fn to_view_px(&self, p: Point2) -> Point2 {
        Point2::new(
            (self.extent.left_m - p.y) / self.metres_per_pixel,
            (self.extent.forward_m - p.x) / self.metres_per_pixel,
        )
    }

    /// A view pixel position back in the ego frame.
    pub fn from_view_px(&self, q: Point2) -> Point2 {
        Point2::new(
            self.extent.forward_m - q.y * self.metres_per_pixel,
            self.extent.left_m - q.x * self.metres_per_pixel,
        )
    }

    /// An ego-frame point in whole-image pixel coordinates.
    pub fn to_image_px(&self, p: Point2) -> Point2 {
        let q = self.to_view_px(p);
        Point2::new(q.x, q.y + self.header_height as f64)
    }

    /// The image pixel that holds an ego-frame point, or `None` when the point is outside the view.
    pub fn pixel_of(&self, p: Point2) -> Option<(u32, u32)> {
        let q = self.to_view_px(p);
        if !(q.x >= 0.0 && q.y >= 0.0 && q.x < self.view_width as f64 && q.y < self.view_height as f64) {
            return None;
        }
        Some((q.x as u32, q.y as u32 + self.header_height))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_layout_is_800_square_with_panels() {
        let l = BevLayout::new(&BevPlotOptions::default());
        assert_eq!((l.view_width, l.view_height), (800, 800));
        assert_eq!(l.width, 800 + 320);
        assert_eq!(l.height, 800 + l.header_height);
        assert_eq!(l.header_height, 2 * (16 + 8) + 12);
        // The rear axle is the view centre; 10 m forward is 100 px up; 5 m left is 50 px left.
        assert_eq!(l.to_view_px(Point2::new(0.0, 0.0)), Point2::new(400.0, 400.0));
        assert_eq!(l.to_view_px(Point2::new(10.0, 5.0)), Point2::new(350.0, 300.0));
        assert_eq!(l.pixel_of(Point2::new(0.05, 0.05)), Some((399, 399 + l.header_height)));
        assert_eq!(l.pixel_of(Point2::new(40.5, 0.0)), None);
        let back = l.from_view_px(l.to_view_px(Point2::new(3.25, -7.5)));
        assert!((back.x - 3.25).abs() < 1e-12 && (back.y + 7.5).abs() < 1e-12);
    }

    #[test]
    fn bad_options_are_sanitized() {
        let opts = BevPlotOptions {
            metres_per_pixel: f64::NAN,
            extent: BevExtent { forward_m: 1e9, backward_m: -3.0, left_m: 10.0, right_m: f64::INFINITY },
            legend: false,
            header: false,
            ..BevPlotOptions::default()
        };
        let l = BevLayout::new(&opts);
        assert_eq!(l.metres_per_pixel, 1e9 / MAX_VIEW_PX as f64, "coarsened to fit");
        assert_eq!((l.view_width, l.view_height), (1, MAX_VIEW_PX));
        assert_eq!((l.width, l.height), (1, MAX_VIEW_PX));
        let l = BevLayout::new(&BevPlotOptions {
            metres_per_pixel: -1.0,
            text_scale: 1000,
            legend_width_px: u32::MAX,
            ..BevPlotOptions::default()
        });
        assert_eq!(l.metres_per_pixel, 0.1);
        assert_eq!((l.text_scale, l.legend_width), (MAX_TEXT_SCALE, MAX_VIEW_PX));
        assert_eq!(l.header_height, 2 * (64 + 32) + 48);
    }
}
