//! Cameras: NAVSIM's eight views with pinhole intrinsics and sensor → ego extrinsics.
//!
//! The sensor frame is the usual camera frame (x right, y down, z forward); extrinsics map sensor coordinates
//! to the ego rear-axle frame (NAVSIM's `sensor2lidar`, whose lidar frame is the ego frame).

use crate::geom::{Mat3, Pose3};
use serde::{Deserialize, Serialize};

/// NAVSIM's camera names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum CameraName {
    #[serde(rename = "CAM_F0")]
    F0,
    #[serde(rename = "CAM_L0")]
    L0,
    #[serde(rename = "CAM_L1")]
    L1,
    #[serde(rename = "CAM_L2")]
    L2,
    #[serde(rename = "CAM_R0")]
    R0,
    #[serde(rename = "CAM_R1")]
    R1,
    #[serde(rename = "CAM_R2")]
    R2,
    #[serde(rename = "CAM_B0")]
    B0,
}

impl CameraName {
    pub const ALL: [CameraName; 8] = [
        CameraName::F0,
        CameraName::L0,
        CameraName::L1,
        CameraName::L2,
        CameraName::R0,
        CameraName::R1,
        CameraName::R2,
        CameraName::B0,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            CameraName::F0 => "CAM_F0",
            CameraName::L0 => "CAM_L0",
            CameraName::L1 => "CAM_L1",
            CameraName::L2 => "CAM_L2",
            CameraName::R0 => "CAM_R0",
            CameraName::R1 => "CAM_R1",
            CameraName::R2 => "CAM_R2",
            CameraName::B0 => "CAM_B0",
        }
    }
    pub fn parse(s: &str) -> Option<CameraName> {
        CameraName::ALL.into_iter().find(|c| c.as_str().eq_ignore_ascii_case(s))
    }
}

impl std::fmt::Display for CameraName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One calibrated camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub name: CameraName,
    pub width: u32,
    pub height: u32,
    /// Pinhole intrinsics K (row-major) for `width` × `height` pixels.
    pub intrinsics: Mat3,
    /// OpenCV distortion (k1, k2, p1, p2, k3); the synthetic world renders undistorted images (zeros).
    pub distortion: [f64; 5],
    /// Sensor → ego (rear axle) transform.
    pub sensor_to_ego: Pose3,
}

impl Camera {
    /// A camera mounted at `translation` (ego frame) looking along `yaw` (ego frame, CCW from forward), pitched
    /// down by `pitch` radians, with horizontal focal length `f` px and the principal point at the image centre.
    pub fn mounted(
        name: CameraName,
        width: u32,
        height: u32,
        f: f64,
        translation: [f64; 3],
        yaw: f64,
        pitch: f64,
    ) -> Camera {
        // Optical axis (sensor z) in the ego frame, then sensor x (right) and y (down).
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let z = [cy * cp, sy * cp, -sp];
        let x = [sy, -cy, 0.0];
        // y = z × x
        let y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
        let rotation = [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]];
        Camera {
            name,
            width,
            height,
            intrinsics: [[f, 0.0, width as f64 / 2.0], [0.0, f, height as f64 / 2.0], [0.0, 0.0, 1.0]],
            distortion: [0.0; 5],
            sensor_to_ego: Pose3 { rotation, translation },
        }
    }

    /// Projects an ego-frame point to pixel coordinates and depth; `None` behind the camera (depth ≤ 1 cm).
    pub fn project_ego_point(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let s = self.sensor_to_ego.inverse().transform_point(p);
        if s[2] <= 0.01 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k[0][0] * s[0] / s[2] + k[0][2], k[1][1] * s[1] / s[2] + k[1][2], s[2]))
    }

    /// The same camera for an image of `width` × `height` (intrinsics scaled).
    pub fn resized(&self, width: u32, height: u32) -> Camera {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let mut k = self.intrinsics;
        k[0][0] *= sx;
        k[0][2] *= sx;
        k[1][1] *= sy;
        k[1][2] *= sy;
        Camera { width, height, intrinsics: k, ..self.clone() }
    }

    /// The same camera for an image of `width` × `height` without changing the aspect of pixels: the
    /// intrinsics are scaled uniformly by `width / self.width`, and the principal point moves by half of the
    /// height difference, as if the scaled image were padded (or cropped) equally at top and bottom. This is how
    /// RAP's 1920 × 1120 renders relate to NAVSIM's 1920 × 1080 cameras (cy 540 → 560).
    pub fn fitted(&self, width: u32, height: u32) -> Camera {
        let s = if self.width > 0 { width as f64 / self.width as f64 } else { 1.0 };
        let mut k = self.intrinsics;
        for row in k.iter_mut().take(2) {
            for v in row.iter_mut() {
                *v *= s;
            }
        }
        k[1][2] += (height as f64 - self.height as f64 * s) / 2.0;
        Camera { width, height, intrinsics: k, ..self.clone() }
    }

    /// The 3 × 4 projection matrix `P = K · [R | t]` from homogeneous ego-frame points to homogeneous pixels
    /// (`[u·d, v·d, d] = P · [x, y, z, 1]`, `d` the depth along the optical axis), with `[R | t]` the ego →
    /// sensor transform. [`Camera::project_ego_point`] is this followed by the division.
    pub fn ego_to_pixel_matrix(&self) -> [[f64; 4]; 3] {
        let e = self.sensor_to_ego.inverse();
        let k = &self.intrinsics;
        let mut p = [[0.0; 4]; 3];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate().take(3) {
                *v = (0..3).map(|m| k[i][m] * e.rotation[m][j]).sum();
            }
            row[3] = (0..3).map(|m| k[i][m] * e.translation[m]).sum();
        }
        p
    }
}

/// NAVSIM's eight-camera rig at 1920 × 1080, with mounting positions and yaw angles like nuPlan's vehicle
/// (F0 forward, L0/R0 ±55°, L1/R1 ±90°, L2/R2 ±125°, B0 backward) and f ≈ 1545 px.
pub fn navsim_rig() -> Vec<Camera> {
    use std::f64::consts::PI;
    let deg = PI / 180.0;
    let spec: [(CameraName, [f64; 3], f64, f64, f64); 8] = [
        (CameraName::F0, [1.7, 0.0, 1.52], 0.0, 1.5, 1545.0),
        (CameraName::L0, [1.6, 0.5, 1.5], 55.0, 1.75, 1555.0),
        (CameraName::L1, [1.05, 0.85, 1.55], 90.0, 2.0, 1565.0),
        (CameraName::L2, [0.1, 0.85, 1.55], 125.0, 2.25, 1575.0),
        (CameraName::R0, [1.6, -0.5, 1.5], -55.0, 2.5, 1585.0),
        (CameraName::R1, [1.05, -0.85, 1.55], -90.0, 2.75, 1595.0),
        (CameraName::R2, [0.1, -0.85, 1.55], -125.0, 3.0, 1605.0),
        (CameraName::B0, [-0.9, 0.0, 1.6], 180.0, 3.25, 1615.0),
    ];
    // The fixture's rig tilts each camera slightly upwards (1.5° … 3.25°): a negative pitch here.
    spec.iter().map(|&(n, t, yaw, up, f)| Camera::mounted(n, 1920, 1080, f, t, yaw * deg, -up * deg)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn front_camera_sees_ahead_and_matches_navsim_rotation() {
        let rig = navsim_rig();
        let f0 = &rig[0];
        // NAVSIM's CAM_F0 sensor2lidar rotation in the fixture: optical axis (0.99966, 0, 0.02618), sensor x = −y_ego.
        let r = f0.sensor_to_ego.rotation;
        assert!((r[0][2] - 0.9996573249755573).abs() < 1e-9, "{r:?}");
        assert!((r[1][0] + 1.0).abs() < 1e-12);
        assert!((r[2][2] - 0.026176948307873153).abs() < 1e-9);
        assert!((r[0][1] - 0.026176948307873153).abs() < 1e-9);
        let (u, v, d) = f0.project_ego_point([21.7, 0.0, 1.52]).unwrap();
        assert!((u - 960.0).abs() < 1e-6 && (d - 20.0).abs() < 0.1, "{u} {v} {d}");
        assert!(f0.project_ego_point([-10.0, 0.0, 0.0]).is_none());
        let b0 = &rig[7];
        assert!(b0.project_ego_point([-10.0, 0.0, 1.0]).is_some());
    }

    #[test]
    fn projection_matrix_matches_projection_and_fitting_keeps_aspect() {
        let f0 = &navsim_rig()[0];
        let p = f0.ego_to_pixel_matrix();
        for q in [[21.7, 0.0, 1.52], [12.0, 3.5, 0.0], [40.0, -7.0, 5.0]] {
            let h: Vec<f64> = (0..3).map(|i| p[i][0] * q[0] + p[i][1] * q[1] + p[i][2] * q[2] + p[i][3]).collect();
            let (u, v, d) = f0.project_ego_point(q).unwrap();
            assert!((h[0] / h[2] - u).abs() < 1e-9 && (h[1] / h[2] - v).abs() < 1e-9 && (h[2] - d).abs() < 1e-9);
        }
        // RAP's 1920 x 1120 render of a 1920 x 1080 camera: same focal length, principal point 20 px lower.
        let tall = f0.fitted(1920, 1120);
        assert_eq!(tall.intrinsics[0][0], 1545.0);
        assert_eq!(tall.intrinsics[1][1], 1545.0);
        assert_eq!(tall.intrinsics[1][2], 560.0);
        let (u0, v0, _) = f0.project_ego_point([30.0, 2.0, 0.0]).unwrap();
        let (u1, v1, _) = tall.project_ego_point([30.0, 2.0, 0.0]).unwrap();
        assert!((u1 - u0).abs() < 1e-9 && (v1 - v0 - 20.0).abs() < 1e-9);
        // Half the width: every pixel coordinate halves (square pixels stay square).
        let half = f0.fitted(960, 540);
        let (u2, v2, _) = half.project_ego_point([30.0, 2.0, 0.0]).unwrap();
        assert!((u2 - u0 / 2.0).abs() < 1e-9 && (v2 - v0 / 2.0).abs() < 1e-9);
    }
}
