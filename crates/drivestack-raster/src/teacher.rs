//! The teacher style: RAP's rasterized twin of a camera image (ARCHITECTURE.md; PEERS.md §3b).
//!
//! What is drawn, bottom-up, on black: lane and lane-connector polygon outlines (light blue, 2 px, skipped
//! beyond 120 m), crosswalks (filled orange-brown with an 8 px light-blue outline), road boundaries (dark red,
//! 10 px), traffic lights of the current frame as 0.5 × 0.5 × 1.0 m cubes 8 m along their lane connector at
//! z = 5 m (red when red, green otherwise: yellow draws green as in RAP), and vehicles, pedestrians and bicycles
//! as cuboids with one colour per face, whatever their class. Every colour is multiplied by the linear depth fade
//! `(120 − d) / 120` (per line segment and per face). The virtual camera sits 2 m behind and 0.8 m above the real
//! one. Widths are RAP's at 1920 px and scale with the image width.
//!
//! Road boundaries: RAP draws the outline of the union of roadblocks and intersections; this renderer draws the
//! map's road-edge boundary lines, which are that outline in nuPlan-style maps (the medians between opposite
//! roadblocks are interior to the union and not drawn). Unlike RAP, cuboids partly outside the image are
//! clipped, not skipped (`skip_partial_cuboids` restores RAP's "fewer than 4 corners inside" rule).

use crate::color::Color;
use crate::render3d::{CameraView, Cuboid, DrawList, Fade};
use drivestack_scene::map::BoundaryKind;
use drivestack_scene::{AgentKind, LightState, Map, Point2, Polygon, Pose2, Scene};

/// RAP's rendering rules as numbers; every field is public.
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherStyle {
    /// Depth of full fade (RAP's `depth_max`), metres.
    pub max_depth_m: f64,
    /// Virtual-camera offset in the ego frame, metres (RAP: 2 m back, 0.8 m up).
    pub virtual_offset_m: [f64; 3],
    /// Map objects farther than this from the ego are not extracted (RAP: 200 m).
    pub map_radius_m: f64,
    pub background: Color,
    pub lane: Color,
    pub lane_width_px: f64,
    pub crosswalk: Color,
    pub crosswalk_outline: Color,
    pub crosswalk_outline_px: f64,
    pub boundary: Color,
    pub boundary_width_px: f64,
    pub light_red: Color,
    pub light_green: Color,
    /// Light cube size (length along the connector, width, height), metres.
    pub light_size_m: [f64; 3],
    /// Station of the light cube along its connector's baseline, metres.
    pub light_station_m: f64,
    /// Height of the light cube's centre, metres.
    pub light_height_m: f64,
    /// Agent cuboid colours: front, back, left, right, top, bottom.
    pub face_colors: [Color; 6],
    /// Image width at which the pixel widths above hold; other widths scale them (at least 1 px).
    pub reference_width_px: u32,
    /// RAP's rule: skip a cuboid with fewer than 4 of its 8 projected corners inside the image.
    pub skip_partial_cuboids: bool,
    pub antialias: bool,
}

impl Default for TeacherStyle {
    fn default() -> Self {
        let top = Color::rgb(58, 12, 163);
        TeacherStyle {
            max_depth_m: 120.0,
            virtual_offset_m: [-2.0, 0.0, 0.8],
            map_radius_m: 200.0,
            background: Color::BLACK,
            lane: Color::rgb(98, 183, 249),
            lane_width_px: 2.0,
            crosswalk: Color::rgb(206, 131, 63),
            crosswalk_outline: Color::rgb(98, 183, 249),
            crosswalk_outline_px: 8.0,
            boundary: Color::rgb(200, 36, 35),
            boundary_width_px: 10.0,
            light_red: Color::rgb(255, 0, 0),
            light_green: Color::rgb(0, 255, 0),
            light_size_m: [0.5, 0.5, 1.0],
            light_station_m: 8.0,
            light_height_m: 5.0,
            face_colors: [
                Color::rgb(247, 37, 133),
                Color::rgb(76, 201, 240),
                Color::rgb(114, 9, 183),
                Color::rgb(67, 97, 238),
                top,
                top,
            ],
            reference_width_px: 1920,
            skip_partial_cuboids: false,
            antialias: false,
        }
    }
}

/// One frame's scene in the ego frame, extracted once and drawn for every camera.
#[derive(Debug, Clone, Default)]
pub struct TeacherScene {
    /// Lane and lane-connector outlines (closed), z = 0.
    pub lane_outlines: Vec<Vec<[f64; 3]>>,
    /// Crosswalk polygons: exterior then holes.
    pub crosswalks: Vec<Vec<Vec<[f64; 3]>>>,
    pub boundaries: Vec<Vec<[f64; 3]>>,
    /// Light cubes and whether they are red.
    pub lights: Vec<(Cuboid, bool)>,
    pub agents: Vec<Cuboid>,
}

/// Ego-frame 3-D points (z = 0) of global points.
pub(crate) fn to_ego3(ego: Pose2, pts: &[Point2]) -> Vec<[f64; 3]> {
    pts.iter()
        .map(|&p| {
            let l = ego.inverse_transform_point(p);
            [l.x, l.y, 0.0]
        })
        .collect()
}

/// Whether a polygon's bounds come within `r` of `c`.
pub(crate) fn near_bounds(poly: &Polygon, c: Point2, r: f64) -> bool {
    near_points(&poly.exterior, c, r)
}

pub(crate) fn near_points(pts: &[Point2], c: Point2, r: f64) -> bool {
    let (mut lo, mut hi) =
        (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in pts {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let dx = (lo.x - c.x).max(c.x - hi.x).max(0.0);
    let dy = (lo.y - c.y).max(c.y - hi.y).max(0.0);
    dx.hypot(dy) <= r
}

impl TeacherScene {
    /// Extracts what RAP draws from the current frame of `scene` over `map`.
    pub fn new(scene: &Scene, map: &Map, style: &TeacherStyle) -> Self {
        let mut out = TeacherScene::default();
        let Some(frame) = scene.frames.get(scene.current_index()) else { return out };
        let ego = frame.ego.pose;
        let c = ego.position();
        let l = &map.layers;
        // Lanes are skipped beyond the fade depth, everything else beyond the map radius.
        let lane_r = style.max_depth_m.min(style.map_radius_m);
        let lane_polys = l.lanes.iter().map(|x| &x.polygon).chain(l.lane_connectors.iter().map(|x| &x.polygon));
        for poly in lane_polys {
            if near_bounds(poly, c, lane_r) {
                out.lane_outlines.push(to_ego3(ego, &poly.exterior));
            }
        }
        for cw in &l.crosswalks {
            if near_bounds(&cw.polygon, c, style.map_radius_m) {
                let mut rings = vec![to_ego3(ego, &cw.polygon.exterior)];
                rings.extend(cw.polygon.holes.iter().map(|h| to_ego3(ego, h)));
                out.crosswalks.push(rings);
            }
        }
        for b in l.boundaries.iter().filter(|b| b.kind == BoundaryKind::RoadEdge) {
            if near_points(b.line.points(), c, style.map_radius_m) {
                out.boundaries.push(to_ego3(ego, b.line.points()));
            }
        }
        let [ll, lw, lh] = style.light_size_m;
        for light in &frame.traffic_lights {
            let Some(conn) = map.connector(light.lane_connector_id) else { continue };
            if conn.baseline.len() < 2 {
                continue;
            }
            let s = style.light_station_m.min(conn.baseline.length());
            let p = ego.relative(conn.baseline.interpolate(s));
            if !p.is_finite() || p.position().norm() > style.map_radius_m {
                continue;
            }
            let cube =
                Cuboid { center: [p.x, p.y, style.light_height_m], yaw: p.heading, length: ll, width: lw, height: lh };
            out.lights.push((cube, light.state == LightState::Red));
        }
        for a in &frame.agents {
            if !matches!(a.kind, AgentKind::Vehicle | AgentKind::Pedestrian | AgentKind::Bicycle) {
                continue;
            }
            let p = ego.relative(a.pose);
            if !p.is_finite() || p.position().norm() > style.map_radius_m {
                continue;
            }
            out.agents.push(Cuboid::on_ground(p.x, p.y, p.heading, a.length, a.width, a.height));
        }
        out
    }

    /// Appends this scene's primitives for `view` to `list`, in RAP's drawing order.
    pub fn draw(&self, view: &CameraView, style: &TeacherStyle, list: &mut DrawList) {
        let fade = Some(Fade { max_depth: style.max_depth_m });
        let scale = view.width as f64 / style.reference_width_px.max(1) as f64;
        let px = |w: f64| (w * scale).max(1.0);
        for ring in &self.lane_outlines {
            list.polyline_closed(view, ring, px(style.lane_width_px), style.lane, fade);
        }
        for rings in &self.crosswalks {
            list.ground_polygon(view, rings, style.crosswalk, fade);
            list.polyline_closed(view, &rings[0], px(style.crosswalk_outline_px), style.crosswalk_outline, fade);
        }
        for line in &self.boundaries {
            list.polyline(view, line, px(style.boundary_width_px), style.boundary, fade);
        }
        for (cube, red) in &self.lights {
            let c = if *red { style.light_red } else { style.light_green };
            if !style.skip_partial_cuboids || corners_inside(view, cube) >= 4 {
                list.cuboid(view, cube, &[c; 6], fade);
            }
        }
        for b in &self.agents {
            if !style.skip_partial_cuboids || corners_inside(view, b) >= 4 {
                list.cuboid(view, b, &style.face_colors, fade);
            }
        }
    }
}

/// How many of a cuboid's corners project inside the image.
fn corners_inside(view: &CameraView, b: &Cuboid) -> usize {
    b.corners()
        .iter()
        .filter_map(|&p| view.project(p))
        .filter(|&(u, v, _)| u >= 0.0 && v >= 0.0 && u < view.width as f64 && v < view.height as f64)
        .count()
}
