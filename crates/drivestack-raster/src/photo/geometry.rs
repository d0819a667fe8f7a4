//! The photo style's 3-D scene: ego-frame primitives whose colours encode (material, sun lighting, instance).

use super::noise::hash3;
use super::shade::Material;
use super::PhotoStyle;
use crate::canvas::dash_pieces;
use crate::color::Color;
use crate::render3d::{CameraView, Cuboid, DrawList};
use crate::teacher::{near_bounds, near_points, to_ego3};
use drivestack_scene::map::BoundaryKind;
use drivestack_scene::{Agent, AgentKind, LightState, Map, Point2, Polygon, Pose2, Scene};

/// One ego-frame primitive of the photo scene.
#[derive(Debug, Clone)]
pub(crate) enum Prim3 {
    Ground { rings: Vec<Vec<[f64; 3]>>, color: Color },
    Flat { pts: Vec<[f64; 3]>, color: Color },
    Face { pts: Vec<[f64; 3]>, color: Color },
    Box { cuboid: Cuboid, colors: [Color; 6] },
}

impl Prim3 {
    pub(crate) fn draw(&self, view: &CameraView, list: &mut DrawList) {
        match self {
            Prim3::Ground { rings, color } => list.ground_polygon(view, rings, *color, None),
            Prim3::Flat { pts, color } => list.flat_convex(view, pts, *color, None),
            Prim3::Face { pts, color } => list.face(view, pts, *color, None),
            Prim3::Box { cuboid, colors } => list.cuboid(view, cuboid, colors, None),
        }
    }
}

/// The material-buffer colour of a material with sun lighting `lambert` in [0, 1] and an instance number.
fn enc(m: Material, lambert: f64, inst: u8) -> Color {
    Color::rgb(m as u8, (lambert.clamp(0.0, 1.0) * 255.0).round() as u8, inst)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

struct Builder {
    prims: Vec<Prim3>,
    sun: [f64; 3],
}

impl Builder {
    fn ground(&mut self, ego: Pose2, poly: &Polygon, m: Material) {
        let mut rings = vec![to_ego3(ego, &poly.exterior)];
        rings.extend(poly.holes.iter().map(|h| to_ego3(ego, h)));
        self.prims.push(Prim3::Ground { rings, color: enc(m, 1.0, 0) });
    }

    /// A cuboid lit by the sun, one material per face (front, back, left, right, top, bottom).
    fn cuboid(&mut self, b: Cuboid, mats: [Material; 6], inst: u8) {
        let (s, c) = b.yaw.sin_cos();
        let normals = [[c, s, 0.0], [-c, -s, 0.0], [-s, c, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];
        let colors = std::array::from_fn(|i| enc(mats[i], dot(normals[i], self.sun).max(0.0), inst));
        self.prims.push(Prim3::Box { cuboid: b, colors });
    }

    fn solid(&mut self, b: Cuboid, m: Material, inst: u8) {
        self.cuboid(b, [m; 6], inst);
    }

    /// A flat quad on the ground in the ego frame.
    fn flat(&mut self, pts: [Point2; 4], m: Material) {
        self.prims.push(Prim3::Flat { pts: pts.iter().map(|p| [p.x, p.y, 0.0]).collect(), color: enc(m, 1.0, 0) });
    }

    /// Painted line quads along `pts` (ego frame), `offset` metres to the left, `width` wide.
    fn line(&mut self, pts: &[Point2], offset: f64, width: f64, m: Material) {
        for seg in pts.windows(2) {
            let d = seg[1] - seg[0];
            let len = d.norm();
            if !(len > 1e-6) {
                continue;
            }
            let n = d.perp() * (1.0 / len);
            let (a, b) = (n * (offset - width / 2.0), n * (offset + width / 2.0));
            self.flat([seg[0] + a, seg[1] + a, seg[1] + b, seg[0] + b], m);
        }
    }

    fn vehicle(&mut self, p: Pose2, l: f64, w: f64, h: f64, inst: u8) {
        let (l, w, h) = (l.max(0.5), w.max(0.5), h.max(0.5));
        let at = |x: f64, y: f64| p.transform_point(Point2::new(x, y));
        let tall = h > 2.4;
        let r = (h * 0.2).clamp(0.25, 0.55);
        for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let c = at(sx * (l / 2.0 - r - 0.25).max(0.0), sy * (w / 2.0 - 0.1));
            self.solid(
                Cuboid { center: [c.x, c.y, r], yaw: p.heading, length: 2.0 * r, width: 0.24, height: 2.0 * r },
                Material::Tyre,
                inst,
            );
        }
        let z0 = r * 0.7;
        let z1 = if tall { h * 0.8 } else { h * 0.55 };
        let c = at(0.0, 0.0);
        self.solid(
            Cuboid { center: [c.x, c.y, (z0 + z1) / 2.0], yaw: p.heading, length: l, width: w, height: z1 - z0 },
            Material::Body,
            inst,
        );
        let (cab_l, cab_x) = if tall { (l * 0.96, 0.0) } else { (l * 0.55, -0.06 * l) };
        let cc = at(cab_x, 0.0);
        let glass = Material::Glass;
        self.cuboid(
            Cuboid {
                center: [cc.x, cc.y, (z1 + h) / 2.0],
                yaw: p.heading,
                length: cab_l,
                width: w * 0.9,
                height: h - z1,
            },
            [glass, glass, glass, glass, Material::Body, Material::Body],
            inst,
        );
        // Lamps: small boxes set into the front and back of the body.
        let zl = z0 + (z1 - z0) * 0.65;
        for sy in [1.0, -1.0] {
            for (sx, m) in [(1.0, Material::HeadLamp), (-1.0, Material::TailLamp)] {
                let q = at(sx * (l / 2.0 - 0.04), sy * (w / 2.0 - 0.3));
                self.solid(
                    Cuboid { center: [q.x, q.y, zl], yaw: p.heading, length: 0.12, width: 0.32, height: 0.14 },
                    m,
                    inst,
                );
            }
        }
        self.shadow(p, l + 0.3, w + 0.3);
    }

    /// A dark patch under an object, pushed away from the sun.
    fn shadow(&mut self, p: Pose2, l: f64, w: f64) {
        let shift = if self.sun[2] > 0.05 { 0.6 * (1.0 - self.sun[2]) } else { 0.0 };
        let d = Point2::new(-self.sun[0], -self.sun[1]) * shift;
        let b = drivestack_scene::OrientedBox::new(Pose2::new(p.x + d.x, p.y + d.y, p.heading), l, w);
        self.flat(b.corners(), Material::Shadow);
    }

    fn pedestrian(&mut self, p: Pose2, h: f64, inst: u8) {
        let h = h.clamp(0.8, 2.2);
        let at = |x: f64, y: f64| p.transform_point(Point2::new(x, y));
        for sy in [0.1, -0.1] {
            let q = at(0.0, sy);
            self.solid(
                Cuboid { center: [q.x, q.y, 0.235 * h], yaw: p.heading, length: 0.16, width: 0.14, height: 0.47 * h },
                Material::Clothes,
                inst.wrapping_add(3),
            );
        }
        let c = at(0.0, 0.0);
        self.solid(
            Cuboid { center: [c.x, c.y, 0.635 * h], yaw: p.heading, length: 0.26, width: 0.44, height: 0.33 * h },
            Material::Clothes,
            inst,
        );
        self.solid(
            Cuboid { center: [c.x, c.y, 0.9 * h], yaw: p.heading, length: 0.2, width: 0.18, height: 0.2 * h },
            Material::Skin,
            inst,
        );
        self.shadow(p, 0.5, 0.6);
    }

    fn bicycle(&mut self, p: Pose2, l: f64, h: f64, inst: u8) {
        let l = l.clamp(1.0, 2.5);
        let at = |x: f64| p.transform_point(Point2::new(x, 0.0));
        for sx in [1.0, -1.0] {
            let q = at(sx * l * 0.32);
            self.solid(
                Cuboid { center: [q.x, q.y, 0.34], yaw: p.heading, length: 0.68, width: 0.05, height: 0.68 },
                Material::Tyre,
                inst,
            );
        }
        let c = at(0.0);
        self.solid(
            Cuboid { center: [c.x, c.y, 0.6], yaw: p.heading, length: l * 0.6, width: 0.06, height: 0.12 },
            Material::Pole,
            inst,
        );
        let rider = at(-0.1);
        let hr = h.clamp(1.2, 2.2);
        self.solid(
            Cuboid {
                center: [rider.x, rider.y, 0.62 * hr],
                yaw: p.heading,
                length: 0.3,
                width: 0.4,
                height: 0.36 * hr,
            },
            Material::Clothes,
            inst,
        );
        self.solid(
            Cuboid {
                center: [rider.x, rider.y, 0.9 * hr],
                yaw: p.heading,
                length: 0.2,
                width: 0.18,
                height: 0.18 * hr,
            },
            Material::Skin,
            inst,
        );
        self.shadow(p, l, 0.5);
    }

    /// A signal head 8 m along a connector at 5 m height on a mast arm from a pole right of the lane, with the
    /// lamp of `state` lit on the face towards approaching traffic.
    fn traffic_light(&mut self, head: Pose2, state: LightState) {
        let z = 5.0;
        let hz = head.heading;
        self.solid(
            Cuboid { center: [head.x, head.y, z], yaw: hz, length: 0.35, width: 0.38, height: 1.05 },
            Material::Housing,
            0,
        );
        let lamps = [
            (0.32, LightState::Red, Material::LampRed),
            (0.0, LightState::Yellow, Material::LampYellow),
            (-0.32, LightState::Green, Material::LampGreen),
        ];
        for (dz, s, lit) in lamps {
            let q = head.transform_point(Point2::new(-0.2, 0.0));
            let m = if s == state { lit } else { Material::LampOff };
            self.solid(Cuboid { center: [q.x, q.y, z + dz], yaw: hz, length: 0.06, width: 0.24, height: 0.24 }, m, 0);
        }
        let reach = 4.0;
        let pole = head.transform_point(Point2::new(0.0, -reach));
        self.solid(
            Cuboid { center: [pole.x, pole.y, 2.85], yaw: hz, length: 0.2, width: 0.2, height: 5.7 },
            Material::Pole,
            0,
        );
        let arm = head.transform_point(Point2::new(0.0, -reach / 2.0));
        self.solid(
            Cuboid { center: [arm.x, arm.y, 5.6], yaw: hz, length: 0.12, width: reach, height: 0.12 },
            Material::Pole,
            0,
        );
    }

    fn agent(&mut self, a: &Agent, p: Pose2) {
        let inst = (hash3(0, 0, 0, a.track_token.bytes().fold(7u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64)))
            & 0xff) as u8;
        match a.kind {
            AgentKind::Vehicle => self.vehicle(p, a.length, a.width, a.height, inst),
            AgentKind::Pedestrian => self.pedestrian(p, a.height, inst),
            AgentKind::Bicycle => self.bicycle(p, a.length, a.height, inst),
            AgentKind::TrafficCone => self.solid(
                Cuboid::on_ground(p.x, p.y, p.heading, 0.3, 0.3, a.height.clamp(0.4, 1.0)),
                Material::Cone,
                inst,
            ),
            AgentKind::Barrier => self.solid(
                Cuboid::on_ground(p.x, p.y, p.heading, a.length.max(0.2), a.width.max(0.2), a.height.clamp(0.3, 1.5)),
                Material::Barrier,
                inst,
            ),
            AgentKind::CzoneSign | AgentKind::GenericObject => self.solid(
                Cuboid::on_ground(p.x, p.y, p.heading, a.length.max(0.2), a.width.max(0.2), a.height.max(0.2)),
                Material::Generic,
                inst,
            ),
        }
    }
}

/// Builds the photo scene of the current frame (ego frame) with the sun at `sun` (unit vector, ego frame).
pub(crate) fn build(scene: &Scene, map: &Map, style: &PhotoStyle, sun: [f64; 3]) -> Vec<Prim3> {
    let mut b = Builder { prims: Vec::new(), sun };
    let Some(frame) = scene.frames.get(scene.current_index()) else { return b.prims };
    let ego = frame.ego.pose;
    let c = ego.position();
    let r = style.map_radius_m;
    let l = &map.layers;
    let near = |p: &&Polygon| near_bounds(p, c, r);
    for p in l.walkways.iter().map(|a| &a.polygon).filter(near) {
        b.ground(ego, p, Material::Sidewalk);
    }
    for p in l.carpark_areas.iter().map(|a| &a.polygon).filter(near) {
        b.ground(ego, p, Material::Carpark);
    }
    let asphalt = l
        .road_segments
        .iter()
        .map(|a| &a.polygon)
        .chain(l.generic_drivable_areas.iter().map(|a| &a.polygon))
        .chain(l.roadblocks.iter().map(|x| &x.polygon))
        .chain(l.roadblock_connectors.iter().map(|x| &x.polygon));
    for p in asphalt.filter(near) {
        b.ground(ego, p, Material::Asphalt);
    }
    for p in l.intersections.iter().map(|a| &a.polygon).filter(near) {
        b.ground(ego, p, Material::IntersectionAsphalt);
    }
    for cw in l.crosswalks.iter().filter(|a| near(&&a.polygon)) {
        zebra(&mut b, ego, &cw.polygon);
    }
    for s in l.stop_lines.iter().filter(|s| near(&&s.polygon)) {
        b.ground(ego, &s.polygon, Material::MarkingWhite);
    }
    let mw = style.marking_width_m;
    for bd in &l.boundaries {
        if !near_points(bd.line.points(), c, r) {
            continue;
        }
        let pts: Vec<Point2> = bd.line.points().iter().map(|&p| ego.inverse_transform_point(p)).collect();
        match bd.kind {
            BoundaryKind::LaneDivider => {
                for piece in dash_pieces(&pts, style.dash_m, style.gap_m) {
                    b.line(&piece, 0.0, mw, Material::MarkingWhite);
                }
            }
            BoundaryKind::Median => {
                b.line(&pts, 0.12, mw, Material::MarkingYellow);
                b.line(&pts, -0.12, mw, Material::MarkingYellow);
            }
            BoundaryKind::RoadEdge => {
                let hgt = style.curb_height_m;
                for seg in pts.windows(2) {
                    let (p, q) = (seg[0], seg[1]);
                    let d = q - p;
                    let len = d.norm();
                    if !(len > 1e-6) {
                        continue;
                    }
                    let n = d.perp() * (1.0 / len);
                    let lam = dot([n.x, n.y, 0.0], sun).abs() * 0.8 + 0.1;
                    let pts = vec![[p.x, p.y, 0.0], [q.x, q.y, 0.0], [q.x, q.y, hgt], [p.x, p.y, hgt]];
                    b.prims.push(Prim3::Face { pts, color: enc(Material::Curb, lam, 0) });
                }
            }
        }
    }
    for light in &frame.traffic_lights {
        let Some(conn) = map.connector(light.lane_connector_id) else { continue };
        if conn.baseline.len() < 2 {
            continue;
        }
        let head = ego.relative(conn.baseline.interpolate(8.0f64.min(conn.baseline.length())));
        if head.is_finite() && head.position().norm() <= r {
            b.traffic_light(head, light.state);
        }
    }
    for a in &frame.agents {
        let p = ego.relative(a.pose);
        if p.is_finite() && p.position().norm() <= r {
            b.agent(a, p);
        }
    }
    b.prims
}

/// Zebra stripes: 0.5 m bars across the crosswalk's long edge every metre, clipped to its bounding rectangle in
/// that direction.
fn zebra(b: &mut Builder, ego: Pose2, poly: &Polygon) {
    let pts: Vec<Point2> = poly.exterior.iter().map(|&p| ego.inverse_transform_point(p)).collect();
    let n = pts.len();
    if n < 3 {
        return;
    }
    let mut best = (0.0, Point2::new(1.0, 0.0));
    for i in 0..n {
        let d = pts[(i + 1) % n] - pts[i];
        if d.norm() > best.0 {
            best = (d.norm(), d * (1.0 / d.norm()));
        }
    }
    let u = best.1;
    let v = u.perp();
    let (mut u0, mut u1, mut v0, mut v1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        u0 = u0.min(p.dot(u));
        u1 = u1.max(p.dot(u));
        v0 = v0.min(p.dot(v));
        v1 = v1.max(p.dot(v));
    }
    let mut s = u0 + 0.25;
    while s + 0.5 <= u1 && s < u0 + 200.0 {
        let q = |a: f64, c: f64| u * a + v * c;
        b.flat([q(s, v0 + 0.1), q(s + 0.5, v0 + 0.1), q(s + 0.5, v1 - 0.1), q(s, v1 - 0.1)], Material::Crosswalk);
        s += 1.0;
    }
}
