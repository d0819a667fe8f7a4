//! A camera as the rasterizer sees it: the scene's calibration fitted to the output size, optionally moved to a
//! virtual viewpoint, with near and far planes and frustum outcodes for culling.

use drivestack_scene::geom::Pose3;
use drivestack_scene::Camera;

/// Outcode bits of a camera-space point (see [`CameraView::outcode`]).
pub(crate) const OUT_NEAR: u8 = 1;
const OUT_FAR: u8 = 2;
const OUT_LEFT: u8 = 4;
const OUT_RIGHT: u8 = 8;
const OUT_TOP: u8 = 16;
const OUT_BOTTOM: u8 = 32;

/// Pinhole projection from the ego frame (x forward, y left, z up, rear axle) to pixels of a `width × height`
/// image. Camera space is the sensor frame (x right, y down, z forward); depth is the camera-space z.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraView {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Ego → camera transform.
    pub ego_to_camera: Pose3,
    /// Camera → ego transform (the inverse).
    pub camera_to_ego: Pose3,
    /// Points closer than this (camera z, metres) are clipped away.
    pub near: f64,
    /// Points farther than this are culled (objects wholly beyond it are not drawn).
    pub far: f64,
}

impl CameraView {
    /// The camera `camera` fitted to `width × height` ([`Camera::fitted`]: uniform scale, centred vertical
    /// padding) and moved by `offset_ego` metres in the ego frame (RAP's virtual camera: `[-2.0, 0.0, 0.8]`).
    pub fn new(camera: &Camera, width: u32, height: u32, offset_ego: [f64; 3]) -> Self {
        let c = camera.fitted(width.max(1), height.max(1));
        let mut camera_to_ego = c.sensor_to_ego;
        for (t, o) in camera_to_ego.translation.iter_mut().zip(offset_ego) {
            *t += o;
        }
        let k = c.intrinsics;
        CameraView {
            width: width.max(1),
            height: height.max(1),
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            ego_to_camera: camera_to_ego.inverse(),
            camera_to_ego,
            near: 0.05,
            far: 1.0e4,
        }
    }

    /// With near and far planes (metres of depth); a non-positive or non-finite near falls back to 0.05 m.
    pub fn with_planes(mut self, near: f64, far: f64) -> Self {
        self.near = if near.is_finite() && near > 0.0 { near } else { 0.05 };
        self.far = if far.is_finite() && far > self.near { far } else { 1.0e4 };
        self
    }

    /// Ego point → camera space.
    #[inline]
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        self.ego_to_camera.transform_point(p)
    }

    /// Camera-space point (depth > 0) → pixel coordinates (pixel `(i, j)` covers `[i, i+1) × [j, j+1)`).
    #[inline]
    pub fn project_camera(&self, c: [f64; 3]) -> (f64, f64) {
        let iz = 1.0 / c[2];
        (self.fx * c[0] * iz + self.cx, self.fy * c[1] * iz + self.cy)
    }

    /// Ego point → `(u, v, depth)`, or `None` in front of the near plane (never a mirrored point).
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let c = self.to_camera(p);
        if !(c[2] >= self.near) {
            return None;
        }
        let (u, v) = self.project_camera(c);
        Some((u, v, c[2]))
    }

    /// Which sides of the view frustum (near, far, left, right, top, bottom; half a pixel of slack at the image
    /// edges) a camera-space point lies outside of. A shape whose points all share an outcode bit is invisible.
    #[inline]
    pub(crate) fn outcode(&self, c: [f64; 3]) -> u8 {
        let z = c[2];
        let mut code = 0;
        if z < self.near {
            code |= OUT_NEAR;
        }
        if z > self.far {
            code |= OUT_FAR;
        }
        // u < 0  ⇔  fx·x + cx·z < 0 (for z > 0); the same half-spaces are used for every z.
        let (u, v) = (self.fx * c[0] + self.cx * z, self.fy * c[1] + self.cy * z);
        let slack = 0.5 * z.abs();
        if u < -slack {
            code |= OUT_LEFT;
        }
        if u > self.width as f64 * z + slack {
            code |= OUT_RIGHT;
        }
        if v < -slack {
            code |= OUT_TOP;
        }
        if v > self.height as f64 * z + slack {
            code |= OUT_BOTTOM;
        }
        code
    }

    /// The camera centre in the ego frame.
    pub fn position_ego(&self) -> [f64; 3] {
        self.camera_to_ego.translation
    }

    /// The direction (ego frame, not normalised, camera-space z = 1) of the ray through pixel position `(u, v)`.
    pub fn ray_ego(&self, u: f64, v: f64) -> [f64; 3] {
        let d = [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0];
        let r = &self.camera_to_ego.rotation;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }

    /// Where the ray through `(u, v)` meets the ground plane z = 0 (ego frame) and its depth, or `None` when the
    /// ray does not go down.
    pub fn ground_point(&self, u: f64, v: f64) -> Option<([f64; 3], f64)> {
        let d = self.ray_ego(u, v);
        let o = self.position_ego();
        if d[2] >= -1e-9 {
            return None;
        }
        let t = -o[2] / d[2];
        Some(([o[0] + t * d[0], o[1] + t * d[1], 0.0], t))
    }
}
