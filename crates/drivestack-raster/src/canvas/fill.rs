//! Scanline polygon filling with exact horizontal coverage and vertical supersampling.
//!
//! Every ring is a closed list of vertices in pixel coordinates (pixel `(i, j)` covers `[i, i+1) × [j, j+1)`).
//! Each pixel row is sampled on [`SUBSAMPLES`] sub-scanlines; on each, the crossings of the active edges give
//! spans under the fill rule, and each span adds its exact horizontal overlap with every pixel. The result is an
//! anti-aliased fill in one pass whatever the number of rings, so holes and unions never double-blend.

use drivestack_scene::Point2;

/// Sub-scanlines per pixel row when anti-aliasing is on.
pub const SUBSAMPLES: usize = 4;

/// Which points count as inside a set of rings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FillRule {
    /// Inside when a ray crosses an odd number of edges: holes are rings inside the exterior, whatever their
    /// orientation.
    EvenOdd,
    /// Inside when the winding number is non-zero: the union of rings of the same orientation.
    NonZero,
}

#[derive(Debug, Clone, Copy)]
struct Edge {
    y_top: f64,
    y_bottom: f64,
    x_at_top: f64,
    dx_dy: f64,
    winding: i32,
}

/// Reusable buffers of the filler, kept by the canvas to avoid allocation per shape.
#[derive(Debug, Default, Clone)]
pub(crate) struct FillScratch {
    edges: Vec<Edge>,
    active: Vec<usize>,
    crossings: Vec<(f64, i32)>,
    /// Partial coverage per pixel of the current row.
    partial: Vec<f32>,
    /// Difference array of full-pixel coverage of the current row.
    full: Vec<f32>,
}

/// Coverage of one pixel row: calls `emit(x, coverage)` for every pixel with coverage > 0, in x order.
/// `width`/`height` bound the raster; `antialias` false samples the pixel centre only (binary coverage).
pub(crate) fn fill_rings<R: AsRef<[Point2]>>(
    scratch: &mut FillScratch,
    rings: &[R],
    rule: FillRule,
    width: u32,
    height: u32,
    antialias: bool,
    mut emit: impl FnMut(u32, u32, f32),
) {
    if width == 0 || height == 0 {
        return;
    }
    let s = &mut *scratch;
    s.edges.clear();
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for ring in rings {
        let ring = ring.as_ref();
        let n = ring.len();
        if n < 3 {
            continue;
        }
        for i in 0..n {
            let (p, q) = (ring[i], ring[(i + 1) % n]);
            if !p.is_finite() || !q.is_finite() || p.y == q.y {
                continue;
            }
            let (top, bottom, winding) = if p.y < q.y { (p, q, 1) } else { (q, p, -1) };
            xmin = xmin.min(top.x.min(bottom.x));
            xmax = xmax.max(top.x.max(bottom.x));
            ymin = ymin.min(top.y);
            ymax = ymax.max(bottom.y);
            s.edges.push(Edge {
                y_top: top.y,
                y_bottom: bottom.y,
                x_at_top: top.x,
                dx_dy: (bottom.x - top.x) / (bottom.y - top.y),
                winding,
            });
        }
    }
    if s.edges.is_empty() || xmax < 0.0 || ymax < 0.0 || xmin >= width as f64 || ymin >= height as f64 {
        return;
    }
    s.edges.sort_by(|a, b| a.y_top.total_cmp(&b.y_top));
    let row0 = ymin.floor().max(0.0) as u32;
    let row1 = (ymax.ceil().min(height as f64) as u32).max(row0);
    // One pixel of slack each side: interpolated crossings may round just outside the vertex bounds.
    let col0 = (xmin.floor() - 1.0).max(0.0) as usize;
    let col1 = ((xmax.ceil() + 1.0).min(width as f64) as usize).max(col0);
    let w = width as usize;
    s.partial.resize(w + 1, 0.0);
    s.full.resize(w + 1, 0.0);
    s.active.clear();
    let samples = if antialias { SUBSAMPLES } else { 1 };
    let weight = 1.0 / samples as f32;
    let mut next_edge = 0;
    for row in row0..row1 {
        let mut any = false;
        for k in 0..samples {
            let sy = row as f64 + (k as f64 + 0.5) / samples as f64;
            while next_edge < s.edges.len() && s.edges[next_edge].y_top <= sy {
                s.active.push(next_edge);
                next_edge += 1;
            }
            let edges = &s.edges;
            s.active.retain(|&e| edges[e].y_bottom > sy);
            s.crossings.clear();
            for &e in &s.active {
                let edge = &edges[e];
                if edge.y_top <= sy {
                    s.crossings.push((edge.x_at_top + (sy - edge.y_top) * edge.dx_dy, edge.winding));
                }
            }
            if s.crossings.len() < 2 {
                continue;
            }
            s.crossings.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut wind = 0;
            let mut span_start = 0.0;
            for &(x, dw) in &s.crossings {
                let was_inside = inside(rule, wind);
                wind += dw;
                let is_inside = inside(rule, wind);
                if !was_inside && is_inside {
                    span_start = x;
                } else if was_inside && !is_inside {
                    any |= add_span(&mut s.partial, &mut s.full, span_start, x, w, weight, antialias);
                }
            }
        }
        if !any {
            continue;
        }
        let mut run = 0.0f32;
        for x in col0..=col1.min(w - 1) {
            run += s.full[x];
            let c = (run + s.partial[x]).min(1.0);
            s.full[x] = 0.0;
            s.partial[x] = 0.0;
            if c > 1.0 / 512.0 {
                emit(x as u32, row, c);
            }
        }
        s.full[w] = 0.0;
        s.partial[w] = 0.0;
    }
}

fn inside(rule: FillRule, winding: i32) -> bool {
    match rule {
        FillRule::EvenOdd => winding % 2 != 0,
        FillRule::NonZero => winding != 0,
    }
}

/// Adds the span `[xa, xb)` of one sub-scanline; returns whether it touched the raster.
fn add_span(partial: &mut [f32], full: &mut [f32], xa: f64, xb: f64, w: usize, weight: f32, antialias: bool) -> bool {
    if antialias {
        let (xa, xb) = (xa.max(0.0), xb.min(w as f64));
        if xb <= xa {
            return false;
        }
        let i0 = xa.floor() as usize;
        let i1 = xb.floor() as usize;
        if i0 == i1 {
            partial[i0] += (xb - xa) as f32 * weight;
        } else {
            partial[i0] += (i0 as f64 + 1.0 - xa) as f32 * weight;
            full[i0 + 1] += weight;
            full[i1] -= weight;
            if i1 < w {
                partial[i1] += (xb - i1 as f64) as f32 * weight;
            }
        }
        true
    } else {
        // Pixel i is covered when its centre i + 0.5 lies in [xa, xb).
        let i0 = (xa - 0.5).ceil().max(0.0);
        let i1 = (xb - 0.5).ceil().min(w as f64);
        if i1 <= i0 {
            return false;
        }
        full[i0 as usize] += weight;
        full[i1 as usize] -= weight;
        true
    }
}
