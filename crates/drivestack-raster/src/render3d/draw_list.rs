//! The draw list: 3-D primitives (ego frame) projected once per camera into screen-space primitives that the
//! band rasterizer fills in order.
//!
//! - ground polygons with holes (even-odd, any shape, no depth test: they lie under everything else);
//! - thick polylines of a width in pixels (one quad per segment, discs at joins; no depth test);
//! - flat convex polygons without depth (road markings, crosswalk stripes);
//! - faces with depth (convex planar polygons, z-buffered with perspective-correct depth), and cuboids as six
//!   of them with per-face colours and back-face culling.
//!
//! Everything is clipped at the near plane in camera space before projection and culled by the frustum.
//! Colours may fade linearly with depth ([`Fade`]), per segment or per face as RAP does.

use super::clip::{clip_ring, clip_segment};
use super::view::{CameraView, OUT_NEAR};
use crate::color::Color;
use drivestack_scene::Point2;

/// Linear depth fade: a colour is multiplied by `(max_depth − d) / max_depth` at depth `d` (RAP's
/// `depth_max`); primitives at or beyond `max_depth` are not drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fade {
    pub max_depth: f64,
}

impl Fade {
    /// The faded colour at depth `d`, or `None` when it is fully faded.
    fn apply(fade: Option<Fade>, c: Color, d: f64) -> Option<[u8; 3]> {
        match fade {
            None => Some([c.r, c.g, c.b]),
            Some(f) => {
                let a = (f.max_depth - d) / f.max_depth;
                if !(a > 0.0) {
                    return None;
                }
                let a = a.min(1.0);
                let m = |v: u8| (v as f64 * a).round() as u8;
                Some([m(c.r), m(c.g), m(c.b)])
            }
        }
    }
}

/// A box in the ego frame: geometric centre, yaw about +z, and its full extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    pub center: [f64; 3],
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

/// Face order of [`Cuboid`] colours: front (+x of the box), back, left (+y), right, top, bottom.
pub const CUBOID_FACES: [&str; 6] = ["front", "back", "left", "right", "top", "bottom"];

impl Cuboid {
    /// A box standing on the ground (z = 0) at `(x, y)`.
    pub fn on_ground(x: f64, y: f64, yaw: f64, length: f64, width: f64, height: f64) -> Self {
        Cuboid { center: [x, y, height / 2.0], yaw, length, width, height }
    }

    /// The 8 corners: index bits (x sign, y sign, z sign) with bit set = positive side.
    pub fn corners(&self) -> [[f64; 3]; 8] {
        let (s, c) = self.yaw.sin_cos();
        let mut out = [[0.0; 3]; 8];
        for (i, o) in out.iter_mut().enumerate() {
            let lx = if i & 1 != 0 { self.length / 2.0 } else { -self.length / 2.0 };
            let ly = if i & 2 != 0 { self.width / 2.0 } else { -self.width / 2.0 };
            let lz = if i & 4 != 0 { self.height / 2.0 } else { -self.height / 2.0 };
            *o = [self.center[0] + c * lx - s * ly, self.center[1] + s * lx + c * ly, self.center[2] + lz];
        }
        out
    }

    /// Corner indices of each face (in [`CUBOID_FACES`] order) and its outward normal, ego frame.
    fn faces(&self) -> [([usize; 4], [f64; 3]); 6] {
        let (s, c) = self.yaw.sin_cos();
        [
            ([1, 3, 7, 5], [c, s, 0.0]),
            ([0, 4, 6, 2], [-c, -s, 0.0]),
            ([2, 6, 7, 3], [-s, c, 0.0]),
            ([0, 1, 5, 4], [s, -c, 0.0]),
            ([4, 5, 7, 6], [0.0, 0.0, 1.0]),
            ([0, 2, 3, 1], [0.0, 0.0, -1.0]),
        ]
    }
}

/// How a screen-space primitive is filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// `start..end` index `verts`: one convex polygon.
    Convex,
    /// `start..end` index `rings`: rings filled with the even-odd rule.
    Rings,
}

/// One screen-space primitive.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Prim {
    pub kind: Kind,
    pub start: u32,
    pub end: u32,
    pub color: [u8; 3],
    /// Inverse depth as a plane over pixel positions: `1/z = a·u + b·v + c`; `None` for no depth test.
    pub depth: Option<[f64; 3]>,
    pub y_min: f64,
    pub y_max: f64,
}

/// Screen-space primitives of one camera in drawing order, built from 3-D primitives by the methods below.
#[derive(Debug, Clone, Default)]
pub struct DrawList {
    pub(crate) verts: Vec<Point2>,
    pub(crate) rings: Vec<(u32, u32)>,
    pub(crate) prims: Vec<Prim>,
    scratch_cam: Vec<[f64; 3]>,
    scratch_clip: Vec<[f64; 3]>,
}

/// Segments longer than this (metres) are split before projection, so that the per-segment depth fade is smooth.
pub const MAX_SEGMENT_M: f64 = 4.0;

impl DrawList {
    pub fn new() -> Self {
        Self::default()
    }
    /// Removes every primitive (buffers are kept).
    pub fn clear(&mut self) {
        self.verts.clear();
        self.rings.clear();
        self.prims.clear();
    }
    /// Number of screen-space primitives.
    pub fn len(&self) -> usize {
        self.prims.len()
    }
    pub fn is_empty(&self) -> bool {
        self.prims.is_empty()
    }

    /// A ground polygon (or any non-convex flat shape): `rings` are the exterior and its holes, filled under the
    /// even-odd rule; with `fade`, its colour fades at the depth of its nearest visible vertex.
    pub fn ground_polygon<R: AsRef<[[f64; 3]]>>(
        &mut self,
        view: &CameraView,
        rings: &[R],
        color: Color,
        fade: Option<Fade>,
    ) {
        let start = self.rings.len() as u32;
        let (mut y_min, mut y_max, mut d_min) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
        for ring in rings {
            let ring = ring.as_ref();
            if ring.len() < 3 {
                continue;
            }
            self.scratch_cam.clear();
            let mut and = u8::MAX;
            for &p in ring {
                let c = view.to_camera(p);
                and &= view.outcode(c);
                self.scratch_cam.push(c);
            }
            if and != 0 {
                continue;
            }
            clip_ring(&self.scratch_cam, view.near, &mut self.scratch_clip);
            if self.scratch_clip.len() < 3 {
                continue;
            }
            let r0 = self.verts.len() as u32;
            for &c in &self.scratch_clip {
                let (u, v) = view.project_camera(c);
                y_min = y_min.min(v);
                y_max = y_max.max(v);
                d_min = d_min.min(c[2]);
                self.verts.push(Point2::new(u, v));
            }
            self.rings.push((r0, self.verts.len() as u32));
        }
        let end = self.rings.len() as u32;
        if end == start {
            return;
        }
        let Some(color) = Fade::apply(fade, color, d_min) else {
            self.rings.truncate(start as usize);
            return;
        };
        self.prims.push(Prim { kind: Kind::Rings, start, end, color, depth: None, y_min, y_max });
    }

    /// A flat convex polygon without depth test (markings on the road); faded at its centre's depth.
    pub fn flat_convex(&mut self, view: &CameraView, pts: &[[f64; 3]], color: Color, fade: Option<Fade>) {
        self.convex(view, pts, color, fade, false);
    }

    /// A planar convex face with a depth test. Faces are two-sided; use [`DrawList::cuboid`] for back-face
    /// culling.
    pub fn face(&mut self, view: &CameraView, pts: &[[f64; 3]], color: Color, fade: Option<Fade>) {
        self.convex(view, pts, color, fade, true);
    }

    fn convex(&mut self, view: &CameraView, pts: &[[f64; 3]], color: Color, fade: Option<Fade>, depth: bool) {
        if pts.len() < 3 {
            return;
        }
        self.scratch_cam.clear();
        let mut and = u8::MAX;
        let mut or = 0u8;
        let mut dsum = 0.0;
        for &p in pts {
            let c = view.to_camera(p);
            let code = view.outcode(c);
            and &= code;
            or |= code;
            dsum += c[2];
            self.scratch_cam.push(c);
        }
        if and != 0 {
            return;
        }
        let Some(color) = Fade::apply(fade, color, (dsum / pts.len() as f64).max(0.0)) else { return };
        if or & OUT_NEAR != 0 {
            clip_ring(&self.scratch_cam, view.near, &mut self.scratch_clip);
            std::mem::swap(&mut self.scratch_cam, &mut self.scratch_clip);
            if self.scratch_cam.len() < 3 {
                return;
            }
        }
        self.push_convex_camera(view, color, depth);
    }

    /// Pushes `scratch_cam` (camera space, all in front of the near plane) as a convex primitive.
    fn push_convex_camera(&mut self, view: &CameraView, color: [u8; 3], depth: bool) {
        let start = self.verts.len() as u32;
        let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for &c in &self.scratch_cam {
            let (u, v) = view.project_camera(c);
            y_min = y_min.min(v);
            y_max = y_max.max(v);
            self.verts.push(Point2::new(u, v));
        }
        let plane = if depth {
            match depth_plane(&self.verts[start as usize..], &self.scratch_cam) {
                Some(p) => Some(p),
                None => {
                    self.verts.truncate(start as usize);
                    return;
                }
            }
        } else {
            None
        };
        let end = self.verts.len() as u32;
        self.prims.push(Prim { kind: Kind::Convex, start, end, color, depth: plane, y_min, y_max });
    }

    /// A polyline `width_px` pixels wide (quads per segment, octagons at the joins of lines 3 px or wider), no
    /// depth test. Segments longer than [`MAX_SEGMENT_M`] are split, and each piece fades at its mid depth.
    pub fn polyline(&mut self, view: &CameraView, pts: &[[f64; 3]], width_px: f64, color: Color, fade: Option<Fade>) {
        self.polyline_impl(view, pts, width_px, color, fade, false);
    }

    /// A closed polyline (the outline of a ring).
    pub fn polyline_closed(
        &mut self,
        view: &CameraView,
        pts: &[[f64; 3]],
        width_px: f64,
        color: Color,
        fade: Option<Fade>,
    ) {
        self.polyline_impl(view, pts, width_px, color, fade, true);
    }

    fn polyline_impl(
        &mut self,
        view: &CameraView,
        pts: &[[f64; 3]],
        width_px: f64,
        color: Color,
        fade: Option<Fade>,
        closed: bool,
    ) {
        let n = pts.len();
        if n < 2 || !(width_px > 0.0) {
            return;
        }
        let hw = width_px / 2.0;
        let joins = width_px >= 3.0;
        let segments = if closed { n } else { n - 1 };
        for i in 0..segments {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            if !len.is_finite() {
                continue;
            }
            let pieces = ((len / MAX_SEGMENT_M).ceil() as usize).clamp(1, 256);
            let (ca, cb) = (view.to_camera(a), view.to_camera(b));
            if view.outcode(ca) & view.outcode(cb) != 0 {
                continue;
            }
            for k in 0..pieces {
                let t0 = k as f64 / pieces as f64;
                let t1 = (k + 1) as f64 / pieces as f64;
                let p0 = lerp3(ca, cb, t0);
                let p1 = lerp3(ca, cb, t1);
                if view.outcode(p0) & view.outcode(p1) != 0 {
                    continue;
                }
                let Some((q0, q1)) = clip_segment(p0, p1, view.near) else { continue };
                let Some(col) = Fade::apply(fade, color, (q0[2] + q1[2]) / 2.0) else { continue };
                let (u0, v0) = view.project_camera(q0);
                let (u1, v1) = view.project_camera(q1);
                self.screen_segment(Point2::new(u0, v0), Point2::new(u1, v1), hw, col);
                // A join where this piece meets the next one (interior vertices of the line only).
                let last_piece = k + 1 == pieces;
                let interior = !last_piece || closed || i + 1 < segments;
                if joins && interior && q1 == p1 {
                    self.screen_disc(Point2::new(u1, v1), hw, col);
                }
            }
        }
    }

    /// A screen-space quad of half-width `hw` around segment `a`–`b`.
    fn screen_segment(&mut self, a: Point2, b: Point2, hw: f64, color: [u8; 3]) {
        let d = b - a;
        let len = d.norm();
        if !(len > 1e-9) || !len.is_finite() {
            return;
        }
        let n = d.perp() * (hw / len);
        self.push_screen_convex(&[a + n, b + n, b - n, a - n], color);
    }

    /// A screen-space octagon of radius `r` (line joins, dots).
    pub(crate) fn screen_disc(&mut self, c: Point2, r: f64, color: [u8; 3]) {
        const K: f64 = std::f64::consts::FRAC_PI_4;
        let pts: [Point2; 8] = std::array::from_fn(|i| {
            let t = (i as f64 + 0.5) * K;
            Point2::new(c.x + r * t.cos(), c.y + r * t.sin())
        });
        self.push_screen_convex(&pts, color);
    }

    /// A convex polygon already in pixel coordinates, no depth.
    pub(crate) fn push_screen_convex(&mut self, pts: &[Point2], color: [u8; 3]) {
        if pts.iter().any(|p| !p.is_finite()) {
            return;
        }
        let start = self.verts.len() as u32;
        let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for &p in pts {
            y_min = y_min.min(p.y);
            y_max = y_max.max(p.y);
            self.verts.push(p);
        }
        let end = self.verts.len() as u32;
        self.prims.push(Prim { kind: Kind::Convex, start, end, color, depth: None, y_min, y_max });
    }

    /// A cuboid with a colour per face ([`CUBOID_FACES`] order), depth-tested, back faces culled; each face
    /// fades at its centre's depth.
    pub fn cuboid(&mut self, view: &CameraView, b: &Cuboid, colors: &[Color; 6], fade: Option<Fade>) {
        let corners = b.corners();
        let mut and = u8::MAX;
        let mut cam = [[0.0; 3]; 8];
        for (c, &p) in cam.iter_mut().zip(&corners) {
            *c = view.to_camera(p);
            and &= view.outcode(*c);
        }
        if and != 0 {
            return;
        }
        let eye = view.position_ego();
        for ((idx, normal), &color) in b.faces().iter().zip(colors) {
            let p0 = corners[idx[0]];
            let to_face = [p0[0] - eye[0], p0[1] - eye[1], p0[2] - eye[2]];
            if normal[0] * to_face[0] + normal[1] * to_face[1] + normal[2] * to_face[2] >= 0.0 {
                continue;
            }
            self.scratch_cam.clear();
            self.scratch_cam.extend(idx.iter().map(|&i| cam[i]));
            let mut and_f = u8::MAX;
            let mut or_f = 0u8;
            let mut dsum = 0.0;
            for c in &self.scratch_cam {
                let code = view.outcode(*c);
                and_f &= code;
                or_f |= code;
                dsum += c[2];
            }
            if and_f != 0 {
                continue;
            }
            let Some(col) = Fade::apply(fade, color, (dsum / 4.0).max(0.0)) else { continue };
            if or_f & OUT_NEAR != 0 {
                clip_ring(&self.scratch_cam, view.near, &mut self.scratch_clip);
                std::mem::swap(&mut self.scratch_cam, &mut self.scratch_clip);
                if self.scratch_cam.len() < 3 {
                    continue;
                }
            }
            self.push_convex_camera(view, col, true);
        }
    }
}

fn lerp3(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// The plane `1/z = a·u + b·v + c` through the projected vertices (`px`) of camera-space points `cam`, from the
/// best-conditioned vertex triple; `None` for a face seen edge-on.
fn depth_plane(px: &[Point2], cam: &[[f64; 3]]) -> Option<[f64; 3]> {
    let n = px.len();
    let mut best = (0.0f64, 0, 1, 2);
    for j in 1..n - 1 {
        for k in j + 1..n {
            let det = (px[j] - px[0]).cross(px[k] - px[0]);
            if det.abs() > best.0.abs() {
                best = (det, 0, j, k);
            }
        }
    }
    let (det, i, j, k) = best;
    if !(det.abs() > 1e-6) {
        return None;
    }
    let (w0, w1, w2) = (1.0 / cam[i][2], 1.0 / cam[j][2], 1.0 / cam[k][2]);
    let (e1, e2) = (px[j] - px[i], px[k] - px[i]);
    let (dw1, dw2) = (w1 - w0, w2 - w0);
    let a = (dw1 * e2.y - dw2 * e1.y) / det;
    let b = (dw2 * e1.x - dw1 * e2.x) / det;
    let c = w0 - a * px[i].x - b * px[i].y;
    Some([a, b, c])
}
