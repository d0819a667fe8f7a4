//! The map part of a BEV plot: areas, crosswalks, lanes, boundaries, stop lines and lane connectors.

use super::legend::Swatch;
use super::options::BevPlotOptions;
use super::painter::Painter;
use crate::canvas::FillRule;
use crate::color::Color;
use drivestack_scene::map::{Area, BoundaryKind};
use drivestack_scene::{Map, Point2, Polygon};

/// Stripe width of crosswalk zebra markings, metres.
const ZEBRA_STRIPE_M: f64 = 0.6;
/// Lane divider dash and gap lengths, metres.
const DIVIDER_DASH_M: f64 = 3.0;
const DIVIDER_GAP_M: f64 = 3.0;
/// Line widths, metres (never thinner than one pixel).
const DIVIDER_WIDTH_M: f64 = 0.15;
const MEDIAN_WIDTH_M: f64 = 0.2;
const ROAD_EDGE_WIDTH_M: f64 = 0.2;

/// Draws every map layer bottom-up.
pub(crate) fn draw_map(p: &mut Painter, map: &Map, opts: &BevPlotOptions) {
    let l = &map.layers;
    let st = p.style.clone();
    fill_areas(p, l.walkways.iter().map(|a| &a.polygon), st.walkway, "walkway");
    fill_areas(p, l.carpark_areas.iter().map(|a| &a.polygon), st.carpark, "carpark");
    let drivable = l
        .road_segments
        .iter()
        .map(|a| &a.polygon)
        .chain(l.generic_drivable_areas.iter().map(|a| &a.polygon))
        .chain(l.roadblocks.iter().map(|r| &r.polygon))
        .chain(l.roadblock_connectors.iter().map(|r| &r.polygon));
    fill_areas(p, drivable, st.drivable, "drivable area");
    fill_areas(p, l.intersections.iter().map(|a| &a.polygon), st.intersection, "intersection");
    draw_crosswalks(p, &l.crosswalks);
    if opts.lane_outlines {
        let width = 1.0;
        let mut any = false;
        for lane in &l.lanes {
            if p.polygon_visible(&lane.polygon) {
                for ring in p.polygon_px(&lane.polygon) {
                    p.canvas.stroke_ring(&ring, width, st.lane_outline);
                }
                any = true;
            }
        }
        if any {
            p.legend.used("lane outline", st.lane_outline, Swatch::Line);
        }
    }
    if opts.lane_connectors {
        let mut any = false;
        for c in &l.lane_connectors {
            if p.points_visible(c.baseline.points(), 0.0) {
                let pts = p.points_px(c.baseline.points());
                p.canvas.stroke_polyline(&pts, 1.0, st.lane_connector);
                any = true;
            }
        }
        if any {
            p.legend.used("lane connector", st.lane_connector, Swatch::Line);
        }
    }
    let mut stop_any = false;
    for s in &l.stop_lines {
        if p.polygon_visible(&s.polygon) {
            let rings = p.polygon_px(&s.polygon);
            p.canvas.fill_rings(&rings, FillRule::EvenOdd, st.stop_line);
            stop_any = true;
        }
    }
    if stop_any {
        p.legend.used("stop line", st.stop_line, Swatch::Line);
    }
    draw_boundaries(p, map);
}

fn fill_areas<'m>(p: &mut Painter, polygons: impl Iterator<Item = &'m Polygon>, color: Color, label: &str) {
    let mut any = false;
    for poly in polygons {
        if p.polygon_visible(poly) {
            let rings = p.polygon_px(poly);
            p.canvas.fill_rings(&rings, FillRule::EvenOdd, color);
            any = true;
        }
    }
    if any {
        p.legend.used(label, color, Swatch::Fill);
    }
}

/// Crosswalks: light stripes across the walking direction (the polygon's longest edge), over the road colour.
fn draw_crosswalks(p: &mut Painter, crosswalks: &[Area]) {
    let st = p.style.clone();
    let mut any = false;
    for cw in crosswalks {
        if !p.polygon_visible(&cw.polygon) {
            continue;
        }
        any = true;
        let rings = p.polygon_px(&cw.polygon);
        let dir = longest_edge_direction(&rings[0]);
        p.canvas.fill_rings(&rings, FillRule::EvenOdd, st.drivable);
        let stripe_px = ZEBRA_STRIPE_M / p.layout.metres_per_pixel;
        let stripe = st.crosswalk_stripe;
        p.canvas.fill_rings_shaded(&rings, FillRule::EvenOdd, |x, y| {
            let along = (x as f64 + 0.5) * dir.x + (y as f64 + 0.5) * dir.y;
            if (along / stripe_px).floor().rem_euclid(2.0) < 1.0 {
                stripe
            } else {
                Color::rgba(0, 0, 0, 0)
            }
        });
    }
    if any {
        p.legend.used("crosswalk", st.crosswalk_stripe, Swatch::Stripes);
    }
}

/// Unit vector along the longest edge of a ring (x axis for degenerate rings).
fn longest_edge_direction(ring: &[Point2]) -> Point2 {
    let n = ring.len();
    let mut best = (0.0, Point2::new(1.0, 0.0));
    for i in 0..n {
        let d = ring[(i + 1) % n] - ring[i];
        let len = d.norm();
        if len.is_finite() && len > best.0 {
            best = (len, d * (1.0 / len));
        }
    }
    best.1
}

fn draw_boundaries(p: &mut Painter, map: &Map) {
    let st = p.style.clone();
    let (mut divider, mut median, mut edge) = (false, false, false);
    let dash = DIVIDER_DASH_M / p.layout.metres_per_pixel;
    let gap = DIVIDER_GAP_M / p.layout.metres_per_pixel;
    // Dividers first so that medians and edges stay on top where lines meet.
    for kind in [BoundaryKind::LaneDivider, BoundaryKind::Median, BoundaryKind::RoadEdge] {
        for b in map.layers.boundaries.iter().filter(|b| b.kind == kind) {
            if !p.points_visible(b.line.points(), 0.5) {
                continue;
            }
            let pts = p.points_px(b.line.points());
            match kind {
                BoundaryKind::LaneDivider => {
                    let w = p.width_px(DIVIDER_WIDTH_M, 1.0);
                    p.canvas.stroke_dashed(&pts, w, dash, gap, st.lane_divider);
                    divider = true;
                }
                BoundaryKind::Median => {
                    let w = p.width_px(MEDIAN_WIDTH_M, 1.5);
                    p.canvas.stroke_polyline(&pts, w, st.median);
                    median = true;
                }
                BoundaryKind::RoadEdge => {
                    let w = p.width_px(ROAD_EDGE_WIDTH_M, 1.5);
                    p.canvas.stroke_polyline(&pts, w, st.road_edge);
                    edge = true;
                }
            }
        }
    }
    if divider {
        p.legend.used("lane divider", st.lane_divider, Swatch::Dashed);
    }
    if median {
        p.legend.used("median", st.median, Swatch::Line);
    }
    if edge {
        p.legend.used("road edge", st.road_edge, Swatch::Line);
    }
}
