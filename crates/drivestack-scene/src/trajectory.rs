//! Trajectories: NAVSIM's 8 ego-local rear-axle poses at 0.5 s (t = 0.5 … 4.0 s).

use crate::geom::Pose2;
use serde::{Deserialize, Serialize};

/// Poses of a NAVSIM trajectory.
pub const TRAJECTORY_POSES: usize = 8;
/// Seconds between poses.
pub const TRAJECTORY_INTERVAL_S: f64 = 0.5;

/// A sequence of poses at a fixed interval, ego-local (rear axle at t = 0 is the origin) unless stated otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub poses: Vec<Pose2>,
    pub interval_s: f64,
}

impl Trajectory {
    pub fn new(poses: Vec<Pose2>, interval_s: f64) -> Self {
        Self { poses, interval_s }
    }
    /// Euclidean displacement errors: (ADE, FDE) of `self` against `other` over their common poses.
    pub fn displacement_errors(&self, other: &Trajectory) -> (f64, f64) {
        let n = self.poses.len().min(other.poses.len());
        if n == 0 {
            return (0.0, 0.0);
        }
        let d: Vec<f64> = (0..n).map(|i| self.poses[i].position().distance(other.poses[i].position())).collect();
        (d.iter().sum::<f64>() / n as f64, d[n - 1])
    }
    /// Each pose mapped by `f`.
    pub fn map(&self, f: impl Fn(Pose2) -> Pose2) -> Trajectory {
        Trajectory::new(self.poses.iter().map(|&p| f(p)).collect(), self.interval_s)
    }
}
