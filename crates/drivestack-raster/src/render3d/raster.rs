//! The band rasterizer: fills a [`DrawList`] into an RGB image with a z-buffer, in horizontal bands of rows that
//! rayon renders in parallel. Every band draws the primitives that reach it in list order, so the result does not
//! depend on the number of threads.
//!
//! Without anti-aliasing, a pixel is covered when its centre is inside a primitive (integer scanline spans; the
//! half-open rule gives shared edges to exactly one side). With anti-aliasing, coverage comes from the canvas
//! filler (exact horizontal coverage, 4 sub-scanlines) and is blended; the depth test uses the pixel centre.

use super::draw_list::{DrawList, Kind, Prim};
use crate::canvas::{fill_rings, FillRule, FillScratch};
use crate::color::Color;
use drivestack_scene::Point2;
use image::RgbImage;
use rayon::prelude::*;

/// Rows per band (a unit of parallel work).
const BAND_ROWS: usize = 64;

/// Renders draw lists; keeps its z-buffer between frames.
#[derive(Debug, Clone, Default)]
pub struct Rasterizer {
    /// Anti-aliased edges (blended coverage) instead of pixel-centre sampling.
    pub antialias: bool,
    depth: Vec<f32>,
}

/// What a band pass sees after rasterizing: its rows of the image (`y0..y0 + rows`), and the inverse depth
/// (1 / camera z, 0 where no depth-tested primitive was drawn) of each of its pixels.
pub(crate) struct Band<'a> {
    pub color: &'a mut [u8],
    pub inv_depth: &'a [f32],
    pub width: usize,
    pub y0: usize,
    pub rows: usize,
}

impl Rasterizer {
    pub fn new(antialias: bool) -> Self {
        Self { antialias, depth: Vec::new() }
    }

    /// Clears `image` to `background` and draws `list` into it.
    pub fn render(&mut self, list: &DrawList, image: &mut RgbImage, background: Color) {
        self.render_with(list, image, background, |_| {});
    }

    /// Like [`Rasterizer::render`], then runs `post` on every band (a shading pass, in parallel).
    pub(crate) fn render_with(
        &mut self,
        list: &DrawList,
        image: &mut RgbImage,
        background: Color,
        post: impl Fn(Band<'_>) + Sync,
    ) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if w == 0 || h == 0 {
            return;
        }
        self.depth.resize(w * h, 0.0);
        let aa = self.antialias;
        let bg = [background.r, background.g, background.b];
        let color: &mut [u8] = image;
        color.par_chunks_mut(BAND_ROWS * w * 3).zip(self.depth.par_chunks_mut(BAND_ROWS * w)).enumerate().for_each(
            |(k, (color, depth))| {
                let y0 = k * BAND_ROWS;
                let rows = color.len() / (w * 3);
                let mut band = BandRaster { color, depth, w, y0, rows, aa, scratch: Scratch::default() };
                band.draw(list, bg);
                post(Band { color: band.color, inv_depth: band.depth, width: w, y0, rows });
            },
        );
    }
}

#[derive(Default)]
struct Scratch {
    fill: FillScratch,
    pts: Vec<Point2>,
    ranges: Vec<(usize, usize)>,
}

struct BandRaster<'a> {
    color: &'a mut [u8],
    depth: &'a mut [f32],
    w: usize,
    y0: usize,
    rows: usize,
    aa: bool,
    scratch: Scratch,
}

/// Rows `j` (absolute) whose centre `j + 0.5` lies in `[y_min, y_max)`, intersected with `[lo, hi)`.
#[inline]
fn row_range(y_min: f64, y_max: f64, lo: usize, hi: usize) -> (usize, usize) {
    let a = (y_min - 0.5).ceil().max(lo as f64).min(hi as f64) as usize;
    let b = (y_max - 0.5).ceil().max(lo as f64).min(hi as f64) as usize;
    (a, b.max(a))
}

impl BandRaster<'_> {
    fn draw(&mut self, list: &DrawList, bg: [u8; 3]) {
        if bg[0] == bg[1] && bg[1] == bg[2] {
            self.color.fill(bg[0]);
        } else {
            for px in self.color.chunks_exact_mut(3) {
                px.copy_from_slice(&bg);
            }
        }
        let (lo, hi) = (self.y0, self.y0 + self.rows);
        // Clear the z-buffer only on the rows that depth-tested primitives reach.
        let (mut d0, mut d1) = (hi, lo);
        for p in list.prims.iter().filter(|p| p.depth.is_some()) {
            let (a, b) = row_range(p.y_min - 1.0, p.y_max + 1.0, lo, hi);
            if a < b {
                d0 = d0.min(a);
                d1 = d1.max(b);
            }
        }
        if d0 < d1 {
            self.depth[(d0 - lo) * self.w..(d1 - lo) * self.w].fill(0.0);
        }
        for p in &list.prims {
            if p.y_max < lo as f64 - 1.0 || p.y_min > hi as f64 + 1.0 {
                continue;
            }
            match (p.kind, self.aa) {
                (Kind::Convex, false) => self.convex(list, p),
                _ => self.coverage(list, p),
            }
        }
    }

    /// Pixel-centre scanline fill of a convex polygon, with the depth test when it has a depth plane.
    fn convex(&mut self, list: &DrawList, p: &Prim) {
        let pts = &list.verts[p.start as usize..p.end as usize];
        let (lo, hi) = (self.y0, self.y0 + self.rows);
        let (r0, r1) = row_range(p.y_min, p.y_max, lo, hi);
        let n = pts.len();
        let w = self.w;
        for j in r0..r1 {
            let yc = j as f64 + 0.5;
            let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
            for e in 0..n {
                let (a, b) = (pts[e], pts[(e + 1) % n]);
                if (a.y <= yc) != (b.y <= yc) {
                    let x = a.x + (yc - a.y) * (b.x - a.x) / (b.y - a.y);
                    xl = xl.min(x);
                    xr = xr.max(x);
                }
            }
            if !(xl < xr) {
                continue;
            }
            let i0 = (xl - 0.5).ceil().max(0.0).min(w as f64) as usize;
            let i1 = (xr - 0.5).ceil().max(0.0).min(w as f64) as usize;
            if i0 >= i1 {
                continue;
            }
            let row = j - lo;
            let line = &mut self.color[(row * w + i0) * 3..(row * w + i1) * 3];
            match p.depth {
                None => {
                    for px in line.chunks_exact_mut(3) {
                        px.copy_from_slice(&p.color);
                    }
                }
                Some([a, b, c]) => {
                    let drow = &mut self.depth[row * w + i0..row * w + i1];
                    let mut z = a * (i0 as f64 + 0.5) + b * yc + c;
                    for (px, d) in line.chunks_exact_mut(3).zip(drow.iter_mut()) {
                        let zf = z as f32;
                        if zf > *d {
                            *d = zf;
                            px.copy_from_slice(&p.color);
                        }
                        z += a;
                    }
                }
            }
        }
    }

    /// Coverage fill through the canvas filler: rings (even-odd) always, convex polygons with anti-aliasing.
    fn coverage(&mut self, list: &DrawList, p: &Prim) {
        let y0 = self.y0 as f64;
        let s = &mut self.scratch;
        s.pts.clear();
        s.ranges.clear();
        let push_ring = |s: &mut Scratch, r: &[Point2]| {
            let a = s.pts.len();
            s.pts.extend(r.iter().map(|q| Point2::new(q.x, q.y - y0)));
            s.ranges.push((a, s.pts.len()));
        };
        match p.kind {
            Kind::Convex => push_ring(s, &list.verts[p.start as usize..p.end as usize]),
            Kind::Rings => {
                for &(a, b) in &list.rings[p.start as usize..p.end as usize] {
                    push_ring(s, &list.verts[a as usize..b as usize]);
                }
            }
        }
        let rings: Vec<&[Point2]> = s.ranges.iter().map(|&(a, b)| &s.pts[a..b]).collect();
        let (w, color, depth, y0u) = (self.w, &mut *self.color, &mut *self.depth, self.y0);
        let col = Color::rgb(p.color[0], p.color[1], p.color[2]);
        fill_rings(&mut s.fill, &rings, FillRule::EvenOdd, w as u32, self.rows as u32, self.aa, |x, y, cov| {
            let (x, y) = (x as usize, y as usize);
            if let Some([a, b, c]) = p.depth {
                let z = (a * (x as f64 + 0.5) + b * ((y + y0u) as f64 + 0.5) + c) as f32;
                let d = &mut depth[y * w + x];
                if z <= *d {
                    return;
                }
                if cov >= 0.5 {
                    *d = z;
                }
            }
            let i = (y * w + x) * 3;
            blend3(&mut color[i..i + 3], col, cov);
        });
    }
}

#[inline]
fn blend3(px: &mut [u8], c: Color, cov: f32) {
    if cov >= 1.0 {
        px.copy_from_slice(&[c.r, c.g, c.b]);
        return;
    }
    let mix = |d: u8, s: u8| (d as f32 + (s as f32 - d as f32) * cov).round() as u8;
    px[0] = mix(px[0], c.r);
    px[1] = mix(px[1], c.g);
    px[2] = mix(px[2], c.b);
}
