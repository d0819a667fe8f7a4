//! SE(3) poses, rotation matrices and quaternions (camera extrinsics, NAVSIM ego2global).

use serde::{Deserialize, Serialize};

/// A row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// A unit quaternion (w, x, y, z), the order of nuPlan and OpenScene. Serialized as `[w, x, y, z]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 4]", into = "[f64; 4]")]
pub struct Quaternion {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion { w: 1.0, x: 0.0, y: 0.0, z: 0.0 };

    /// Rotation about +z by `yaw`.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion { w: c, x: 0.0, y: 0.0, z: s }
    }

    /// Yaw as pyquaternion's `yaw_pitch_roll[0]` computes it (what navsim and OpenScene use):
    /// `atan2(2(w·z − x·y), 1 − 2(y² + z²))`, after normalising only when |1 − |q|²| ≥ 1e-14.
    pub fn yaw(self) -> f64 {
        let n2 = self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z;
        // A zero quaternion stays as it is (pyquaternion skips normalising a zero norm): yaw 0, not NaN.
        let q = if (1.0 - n2).abs() >= 1e-14 && n2 > 0.0 {
            let n = n2.sqrt();
            Quaternion { w: self.w / n, x: self.x / n, y: self.y / n, z: self.z / n }
        } else {
            self
        };
        (2.0 * (q.w * q.z - q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    }

    /// The rotation matrix of the (normalised) quaternion.
    pub fn to_matrix(self) -> Mat3 {
        let n = (self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z).sqrt();
        let (w, x, y, z) = (self.w / n, self.x / n, self.y / n, self.z / n);
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    }
}

impl From<[f64; 4]> for Quaternion {
    fn from(a: [f64; 4]) -> Self {
        Quaternion { w: a[0], x: a[1], y: a[2], z: a[3] }
    }
}
impl From<Quaternion> for [f64; 4] {
    fn from(q: Quaternion) -> Self {
        [q.w, q.x, q.y, q.z]
    }
}

/// A rigid 3-D transform `p ↦ R·p + t` (for a camera: sensor → ego, as NAVSIM's sensor2lidar with an identity
/// lidar2ego).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose3 {
    pub rotation: Mat3,
    pub translation: [f64; 3],
}

impl Pose3 {
    pub const IDENTITY: Pose3 =
        Pose3 { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    pub fn transform_point(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }
    pub fn inverse(&self) -> Pose3 {
        let r = &self.rotation;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let t = &self.translation;
        let nt = [
            -(rt[0][0] * t[0] + rt[0][1] * t[1] + rt[0][2] * t[2]),
            -(rt[1][0] * t[0] + rt[1][1] * t[1] + rt[1][2] * t[2]),
            -(rt[2][0] * t[0] + rt[2][1] * t[1] + rt[2][2] * t[2]),
        ];
        Pose3 { rotation: rt, translation: nt }
    }
    /// `self ∘ other`.
    pub fn compose(&self, other: &Pose3) -> Pose3 {
        let a = &self.rotation;
        let b = &other.rotation;
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        Pose3 { rotation: r, translation: self.transform_point(other.translation) }
    }
}
