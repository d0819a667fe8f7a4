//! The legend: one entry per colour the plot used, in drawing order, and the panel that shows them.

use super::style::BevStyle;
use crate::canvas::Canvas;
use crate::color::Color;
use crate::text::{draw_text, truncate_text, GLYPH_SIZE};
use drivestack_scene::Point2;

/// How a legend entry's sample looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Swatch {
    /// A filled square (areas).
    Fill,
    /// A filled square with zebra stripes (crosswalks).
    Stripes,
    /// A solid line.
    Line,
    /// A dashed line.
    Dashed,
    /// A line with dots (trajectories).
    Dots,
    /// A filled box with a dark outline and a heading tick (agents, the ego).
    Box,
    /// A short thick bar with a dark outline (traffic lights).
    Bar,
}

/// One line of the legend.
#[derive(Debug, Clone, PartialEq)]
pub struct LegendEntry {
    pub label: String,
    pub color: Color,
    pub swatch: Swatch,
}

/// The entries used so far, without duplicates (same label and colour), in first-use order.
#[derive(Debug, Default, Clone)]
pub(crate) struct LegendBuilder {
    entries: Vec<LegendEntry>,
}

impl LegendBuilder {
    pub fn used(&mut self, label: &str, color: Color, swatch: Swatch) {
        if !self.entries.iter().any(|e| e.label == label && e.color == color) {
            self.entries.push(LegendEntry { label: label.to_string(), color, swatch });
        }
    }
    pub fn into_entries(self) -> Vec<LegendEntry> {
        self.entries
    }
}

/// Draws the legend panel into `canvas` at `[x0, x0 + width) × [y0, y0 + height)`: a title, then one row per
/// entry; rows that do not fit are summarized as "+N more".
pub(crate) fn draw_legend(
    canvas: &mut Canvas,
    (x0, y0, width, height): (i64, i64, i64, i64),
    entries: &[LegendEntry],
    style: &BevStyle,
    scale: u32,
) {
    let s = scale.max(1) as i64;
    canvas.fill_rect(x0, y0, x0 + width, y0 + height, style.panel);
    canvas.fill_rect(x0, y0, x0 + s.max(1), y0 + height, style.panel_border);
    let glyph = GLYPH_SIZE as i64 * s;
    let pad = 6 * s;
    let row_h = glyph + 5 * s;
    let swatch_w = 18 * s;
    let label_x = x0 + pad + swatch_w + 4 * s;
    let max_chars = ((x0 + width - pad - label_x) / glyph).max(1) as usize;
    draw_text(canvas, x0 + pad, y0 + pad, "legend", scale, style.text);
    let first_row = y0 + pad + glyph + 4 * s;
    let rows_fit = ((y0 + height - pad - first_row) / row_h).max(0) as usize;
    let (shown, more) = if entries.len() > rows_fit {
        (rows_fit.saturating_sub(1), entries.len() - rows_fit.saturating_sub(1))
    } else {
        (entries.len(), 0)
    };
    for (i, e) in entries.iter().take(shown).enumerate() {
        let y = first_row + i as i64 * row_h;
        let sw = (x0 + pad, y, swatch_w, glyph);
        draw_swatch(canvas, sw, e, style, s as f64);
        draw_text(canvas, label_x, y, &truncate_text(&e.label, max_chars), scale, style.text);
    }
    if more > 0 && rows_fit > 0 {
        let y = first_row + shown as i64 * row_h;
        draw_text(canvas, label_x, y, &format!("+{more} more"), scale, style.text);
    }
}

fn draw_swatch(canvas: &mut Canvas, (x, y, w, h): (i64, i64, i64, i64), e: &LegendEntry, style: &BevStyle, s: f64) {
    let (xf, yf, wf, hf) = (x as f64, y as f64, w as f64, h as f64);
    let mid = yf + hf / 2.0;
    let line = [Point2::new(xf, mid), Point2::new(xf + wf, mid)];
    let rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
        vec![Point2::new(x0, y0), Point2::new(x1, y0), Point2::new(x1, y1), Point2::new(x0, y1)]
    };
    match e.swatch {
        Swatch::Fill => {
            canvas.fill_polygon(&rect(xf, yf, xf + wf, yf + hf), e.color);
            canvas.stroke_ring(&rect(xf, yf, xf + wf, yf + hf), 1.0, style.panel_border);
        }
        Swatch::Stripes => {
            canvas.fill_polygon(&rect(xf, yf, xf + wf, yf + hf), style.drivable);
            let stripe = (wf / 6.0).max(1.0);
            let mut sx = xf;
            while sx < xf + wf {
                canvas.fill_polygon(&rect(sx, yf, (sx + stripe).min(xf + wf), yf + hf), e.color);
                sx += 2.0 * stripe;
            }
            canvas.stroke_ring(&rect(xf, yf, xf + wf, yf + hf), 1.0, style.panel_border);
        }
        Swatch::Line => {
            if e.color == style.lane_divider || e.color == style.stop_line {
                canvas.fill_polygon(&rect(xf, yf, xf + wf, yf + hf), style.drivable);
            }
            canvas.stroke_polyline(&line, 2.0 * s, e.color);
        }
        Swatch::Dashed => {
            canvas.fill_polygon(&rect(xf, yf, xf + wf, yf + hf), style.drivable);
            canvas.stroke_dashed(&line, 2.0 * s, wf / 4.0, wf / 8.0, e.color);
        }
        Swatch::Dots => {
            canvas.stroke_polyline(&line, 1.5 * s, e.color);
            for k in 0..3 {
                canvas.fill_circle(Point2::new(xf + wf * (k as f64 + 0.5) / 3.0, mid), 2.0 * s, e.color);
            }
        }
        Swatch::Box => {
            let r = rect(xf + 1.0, yf + hf * 0.2, xf + wf - 1.0, yf + hf * 0.8);
            canvas.fill_polygon(&r, e.color);
            canvas.stroke_ring(&r, 1.0, style.box_outline);
            canvas.stroke_polyline(
                &[Point2::new(xf + wf / 2.0, mid), Point2::new(xf + wf - 1.0, mid)],
                s,
                style.box_outline,
            );
        }
        Swatch::Bar => {
            let r = rect(xf + wf * 0.35, yf, xf + wf * 0.65, yf + hf);
            canvas.fill_polygon(&r, e.color);
            canvas.stroke_ring(&r, 1.0, style.box_outline);
        }
    }
}
