//! A 2-D canvas over an [`RgbImage`]: anti-aliased filled polygons with holes, thick and dashed polylines,
//! circles, arrows and rectangles, all alpha-blended.
//!
//! Coordinates are pixels as `f64` ([`Point2`] is reused as a pixel-space point): pixel `(i, j)` covers
//! `[i, i+1) × [j, j+1)`, so its centre is `(i + 0.5, j + 0.5)`; x grows right, y grows down. Shapes may extend
//! past the image: they are clipped, never an error. Non-finite vertices are skipped.

mod fill;
mod shapes;
mod stroke;

pub use fill::{FillRule, SUBSAMPLES};
pub use shapes::circle_ring;
pub use stroke::dash_pieces;

use crate::color::Color;
use drivestack_scene::Point2;
pub(crate) use fill::{fill_rings, FillScratch};
use image::{Rgb, RgbImage};

/// A drawing surface that owns its image.
#[derive(Debug, Clone)]
pub struct Canvas {
    image: RgbImage,
    antialias: bool,
    scratch: FillScratch,
}

impl Canvas {
    /// A `width × height` canvas filled with `background`, anti-aliasing on.
    pub fn new(width: u32, height: u32, background: Color) -> Self {
        Self::from_image(RgbImage::from_pixel(width, height, background.to_rgb()))
    }
    /// A canvas drawing over an existing image.
    pub fn from_image(image: RgbImage) -> Self {
        Self { image, antialias: true, scratch: FillScratch::default() }
    }
    /// Turns anti-aliasing on or off. Off, a pixel is covered exactly when its centre is inside the shape, which
    /// is what label rasters need (no mixed colours at edges).
    pub fn set_antialias(&mut self, on: bool) {
        self.antialias = on;
    }
    pub fn antialias(&self) -> bool {
        self.antialias
    }
    pub fn width(&self) -> u32 {
        self.image.width()
    }
    pub fn height(&self) -> u32 {
        self.image.height()
    }
    pub fn image(&self) -> &RgbImage {
        &self.image
    }
    pub fn image_mut(&mut self) -> &mut RgbImage {
        &mut self.image
    }
    pub fn into_image(self) -> RgbImage {
        self.image
    }

    /// Blends `color` over pixel `(x, y)` with weight `color.a / 255 × coverage`; outside the image it does
    /// nothing.
    pub fn blend_pixel(&mut self, x: i64, y: i64, color: Color, coverage: f32) {
        if x < 0 || y < 0 || x >= self.width() as i64 || y >= self.height() as i64 {
            return;
        }
        let p = self.image.get_pixel_mut(x as u32, y as u32);
        blend(p, color, coverage);
    }

    /// Fills the area that `rings` enclose under `rule` with `color`. With [`FillRule::EvenOdd`], a polygon's
    /// holes are simply further rings.
    pub fn fill_rings<R: AsRef<[Point2]>>(&mut self, rings: &[R], rule: FillRule, color: Color) {
        self.fill_rings_shaded(rings, rule, |_, _| color);
    }

    /// Like [`Canvas::fill_rings`] with a colour per pixel: `shader(x, y)` gets the pixel's indices (for
    /// patterns such as zebra stripes).
    pub fn fill_rings_shaded<R: AsRef<[Point2]>>(
        &mut self,
        rings: &[R],
        rule: FillRule,
        shader: impl Fn(u32, u32) -> Color,
    ) {
        let (w, h) = (self.image.width(), self.image.height());
        let image = &mut self.image;
        fill_rings(&mut self.scratch, rings, rule, w, h, self.antialias, |x, y, c| {
            blend(image.get_pixel_mut(x, y), shader(x, y), c)
        });
    }

    /// Fills one simple polygon (a single ring).
    pub fn fill_polygon(&mut self, ring: &[Point2], color: Color) {
        self.fill_rings(&[ring], FillRule::EvenOdd, color);
    }

    /// Copies `src` opaquely with its top-left corner at pixel `(x, y)`, clipped to the canvas (row copies, no
    /// blending).
    pub fn blit(&mut self, src: &RgbImage, x: i64, y: i64) {
        blit(&mut self.image, src, x, y);
    }

    /// Fills the axis-aligned rectangle `[x0, x1) × [y0, y1)` (pixel indices, clipped) with `color`, blended.
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, color: Color) {
        let (w, h) = (self.width() as i64, self.height() as i64);
        for y in y0.max(0)..y1.min(h) {
            for x in x0.max(0)..x1.min(w) {
                blend(self.image.get_pixel_mut(x as u32, y as u32), color, 1.0);
            }
        }
    }
}

/// Copies `src` into `dst` at `(x, y)`, clipped, one row slice at a time.
pub(crate) fn blit(dst: &mut RgbImage, src: &RgbImage, x: i64, y: i64) {
    let (dw, dh) = (dst.width() as i64, dst.height() as i64);
    let (sw, sh) = (src.width() as i64, src.height() as i64);
    let (x0, x1) = (x.max(0), (x + sw).min(dw));
    let (y0, y1) = (y.max(0), (y + sh).min(dh));
    if x1 <= x0 || y1 <= y0 {
        return;
    }
    let n = ((x1 - x0) * 3) as usize;
    let (dst_stride, src_stride) = ((dw * 3) as usize, (sw * 3) as usize);
    let (src_raw, dst_raw) = (src.as_raw(), &mut **dst);
    for row in y0..y1 {
        let d = row as usize * dst_stride + x0 as usize * 3;
        let s = (row - y) as usize * src_stride + (x0 - x) as usize * 3;
        dst_raw[d..d + n].copy_from_slice(&src_raw[s..s + n]);
    }
}

/// `dst ← dst × (1 − a) + src × a` with `a = src.a / 255 × coverage`.
fn blend(dst: &mut Rgb<u8>, src: Color, coverage: f32) {
    let a = (src.a as f32 / 255.0) * coverage.clamp(0.0, 1.0);
    if a >= 1.0 {
        *dst = src.to_rgb();
        return;
    }
    if a <= 0.0 {
        return;
    }
    let mix = |d: u8, s: u8| (d as f32 + (s as f32 - d as f32) * a).round() as u8;
    dst.0 = [mix(dst.0[0], src.r), mix(dst.0[1], src.g), mix(dst.0[2], src.b)];
}

#[cfg(test)]
mod tests;
