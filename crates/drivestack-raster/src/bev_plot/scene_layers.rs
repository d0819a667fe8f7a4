//! The scene part of a BEV plot: traffic lights, agents, the ego, its history, the expert future and extra
//! trajectories.

use super::legend::Swatch;
use super::painter::Painter;
use crate::color::Color;
use crate::text::draw_text;
use drivestack_scene::{Frame, LightState, Map, OrientedBox, Point2, Pose2, Trajectory, PACIFICA};

/// A traffic light's bar across the connector's entry: length across the lane and thickness, metres.
const LIGHT_BAR_LENGTH_M: f64 = 2.4;
const LIGHT_BAR_THICKNESS_M: f64 = 0.8;
/// Trajectory line width and dot radius, metres.
const TRAJECTORY_WIDTH_M: f64 = 0.3;
const TRAJECTORY_DOT_M: f64 = 0.4;

/// Lights of the current frame at the stop-line end (baseline start) of their lane connectors. Red bars are drawn
/// last, so that where connectors of one lane share an entry, a red one shows.
pub(crate) fn draw_lights(p: &mut Painter, map: &Map, frame: &Frame) {
    let st = p.style.clone();
    for state in [LightState::Green, LightState::Yellow, LightState::Red] {
        let (color, label) = st.light(state);
        let mut any = false;
        for light in frame.traffic_lights.iter().filter(|l| l.state == state) {
            let Some(connector) = map.connector(light.lane_connector_id) else { continue };
            let Some(start) = connector.baseline.first() else { continue };
            if !p.points_visible(&[start], LIGHT_BAR_LENGTH_M) {
                continue;
            }
            let heading = connector.baseline.heading_at(0.0);
            let bar =
                OrientedBox::new(Pose2::new(start.x, start.y, heading), LIGHT_BAR_THICKNESS_M, LIGHT_BAR_LENGTH_M);
            let ring = p.points_px(&bar.corners());
            p.canvas.fill_polygon(&ring, color);
            p.canvas.stroke_ring(&ring, 1.0, st.box_outline);
            any = true;
        }
        if any {
            p.legend.used(label, color, Swatch::Bar);
        }
    }
}

/// The frame's agents as filled boxes with an outline and, for moving classes, a heading tick; with
/// `velocity_arrows`, an arrow of one second of motion for agents faster than 0.5 m/s.
pub(crate) fn draw_agents(p: &mut Painter, frame: &Frame, velocity_arrows: bool) {
    let st = p.style.clone();
    for agent in &frame.agents {
        let b = agent.oriented_box();
        if !b.center.is_finite() || !p.points_visible(&[b.center.position()], b.radius()) {
            continue;
        }
        let (color, label) = st.agent(agent.kind);
        let corners = p.points_px(&b.corners());
        draw_box(p, &corners, color, agent.kind.is_dynamic());
        p.legend.used(label, color, Swatch::Box);
        if velocity_arrows && agent.velocity.is_finite() && agent.speed() > 0.5 {
            let from = p.px(b.center.position());
            let to = p.px(b.center.position() + agent.velocity * 1.0);
            let w = p.width_px(0.2, 2.0);
            let head = p.width_px(0.8, 5.0);
            p.canvas.arrow(from, to, w, head, head * 0.8, st.box_outline);
            p.legend.used("velocity (1 s)", st.box_outline, Swatch::Line);
        }
    }
}

/// A box (corners FL, RL, RR, FR in view pixels): fill, outline, and a tick from the centre to the front edge.
fn draw_box(p: &mut Painter, corners: &[Point2], color: Color, tick: bool) {
    let outline = p.style.box_outline;
    p.canvas.fill_polygon(corners, color);
    p.canvas.stroke_ring(corners, 1.0, outline);
    if tick && corners.len() == 4 {
        let centre = (corners[0] + corners[2]) * 0.5;
        let front = (corners[0] + corners[3]) * 0.5;
        p.canvas.stroke_polyline(&[centre, front], 1.5, outline);
    }
}

/// The ego footprint at the origin of the ego frame.
pub(crate) fn draw_ego(p: &mut Painter) {
    let color = p.style.ego;
    let fp = PACIFICA.footprint(Pose2::IDENTITY);
    let corners: Vec<Point2> = fp.corners().iter().map(|&c| p.px_local(c)).collect();
    draw_box(p, &corners, color, true);
    p.legend.used("ego", color, Swatch::Box);
}

/// An ego-local trajectory as a polyline with a dot at each pose; `from_origin` starts the line at the ego.
pub(crate) fn draw_trajectory(p: &mut Painter, t: &Trajectory, from_origin: bool, color: Color, label: &str) {
    let mut pts: Vec<Point2> = Vec::with_capacity(t.poses.len() + 1);
    if from_origin {
        pts.push(Point2::new(0.0, 0.0));
    }
    pts.extend(t.poses.iter().filter(|q| q.is_finite()).map(|q| q.position()));
    let dots = pts.len() - usize::from(from_origin);
    if dots == 0 {
        return;
    }
    let px: Vec<Point2> = pts.iter().map(|&q| p.px_local(q)).collect();
    let w = p.width_px(TRAJECTORY_WIDTH_M, 1.5);
    let r = p.width_px(TRAJECTORY_DOT_M, 2.0);
    p.canvas.stroke_polyline(&px, w, color);
    for q in &px[usize::from(from_origin)..] {
        p.canvas.fill_circle(*q, r, color);
    }
    p.legend.used(label, color, Swatch::Dots);
}

/// A 10 m bar with its label in the view's lower-left corner.
pub(crate) fn draw_scale_bar(p: &mut Painter, text_scale: u32) {
    let len_px = 10.0 / p.layout.metres_per_pixel;
    let h = p.canvas.height() as f64;
    let x0 = 10.0;
    let y = h - 12.0;
    if len_px + 2.0 * x0 > p.canvas.width() as f64 || h < 40.0 {
        return;
    }
    let color = p.style.text;
    p.canvas.stroke_polyline(&[Point2::new(x0, y), Point2::new(x0 + len_px, y)], 3.0, color);
    for x in [x0, x0 + len_px] {
        p.canvas.stroke_polyline(&[Point2::new(x, y - 6.0), Point2::new(x, y + 4.0)], 2.0, color);
    }
    let glyph = (8 * text_scale) as f64;
    draw_text(&mut p.canvas, (x0 + 4.0) as i64, (y - 8.0 - glyph) as i64, "10 m", text_scale, color);
}
