//! Segments: a NAVSIM trajectory (8 ego-local poses at 0.5 s) cut into S = 4 pieces of 1 s, each expressed in
//! the frame of its own start pose (paper §3.1.3: one scale token and one code token per segment).
//!
//! Segment `s` covers t ∈ [s, s + 1] s and holds the poses at t = s + 0.5 and t = s + 1 relative to the pose at
//! t = s (the ego origin for s = 0). Composing the segments one after the other gives the trajectory back.

use crate::error::TrajectoryError;
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::trajectory::{TRAJECTORY_INTERVAL_S, TRAJECTORY_POSES};
use drivestack_scene::{Pose2, Trajectory};

/// Segments per trajectory (S; the planning horizon in seconds).
pub const SEGMENTS: usize = 4;
/// Poses per segment (t + 0.5 s and t + 1 s).
pub const POSES_PER_SEGMENT: usize = 2;
/// Duration of one segment in seconds.
pub const SEGMENT_SECONDS: f64 = 1.0;
/// Action tokens per trajectory: one scale token and one code token per segment (2S).
pub const TOKENS_PER_TRAJECTORY: usize = 2 * SEGMENTS;

/// Segments shorter than this path length (metres) have no meaningful shape: they are treated as standing still.
pub const MIN_SHAPE_LENGTH_M: f64 = 1e-3;

/// One 1 s piece of trajectory: its two poses in the frame of the segment's start pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub poses: [Pose2; POSES_PER_SEGMENT],
}

impl Segment {
    /// Path length of the polyline origin → pose 0 → pose 1 (metres): the segment's magnitude, which the scale
    /// token quantizes.
    pub fn path_length(&self) -> f64 {
        let [a, b] = self.poses;
        a.position().norm() + (b.position() - a.position()).norm()
    }

    /// The segment's normalized shape (positions divided by the path length, headings kept); `None` for a
    /// segment shorter than [`MIN_SHAPE_LENGTH_M`].
    pub fn shape(&self) -> Option<Shape> {
        let m = self.path_length();
        (m >= MIN_SHAPE_LENGTH_M).then(|| Shape { poses: self.poses.map(|p| Pose2::new(p.x / m, p.y / m, p.heading)) })
    }
}

/// A normalized segment shape: positions of unit path length, headings in radians. Headings do not change
/// under uniform scaling of a path, so `scale × shape` is the segment of that path length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    pub poses: [Pose2; POSES_PER_SEGMENT],
}

impl Shape {
    /// The segment of path length `scale` with this shape.
    pub fn scaled(&self, scale: f64) -> Segment {
        Segment { poses: self.poses.map(|p| Pose2::new(p.x * scale, p.y * scale, p.heading)) }
    }

    /// Path length of the shape's positions (1 for a normalized shape).
    pub fn path_length(&self) -> f64 {
        Segment { poses: self.poses }.path_length()
    }

    /// The shape as 6 numbers `[x0, y0, ψ0, x1, y1, ψ1]` (the layout of the stored tensor).
    pub fn to_array(&self) -> [f64; 6] {
        let [a, b] = self.poses;
        [a.x, a.y, a.heading, b.x, b.y, b.heading]
    }

    pub fn from_array(v: [f64; 6]) -> Shape {
        Shape { poses: [Pose2::new(v[0], v[1], v[2]), Pose2::new(v[3], v[4], v[5])] }
    }

    /// The straight, constant-speed shape: half the length at 0.5 s, no heading change.
    pub const STRAIGHT: Shape = Shape { poses: [Pose2::new(0.5, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)] };
}

/// Checks that `traj` is a NAVSIM trajectory: 8 finite poses at 0.5 s.
pub fn check_trajectory(traj: &Trajectory) -> Result<(), TrajectoryError> {
    if traj.poses.len() != TRAJECTORY_POSES {
        return Err(TrajectoryError::WrongLength { found: traj.poses.len(), expected: TRAJECTORY_POSES });
    }
    if (traj.interval_s - TRAJECTORY_INTERVAL_S).abs() > 1e-9 {
        return Err(TrajectoryError::WrongInterval { found: traj.interval_s, expected: TRAJECTORY_INTERVAL_S });
    }
    if let Some(i) = traj.poses.iter().position(|p| !p.is_finite()) {
        return Err(TrajectoryError::NotFinite { pose: i });
    }
    Ok(())
}

/// The start pose of segment `s` in the trajectory's frame (the origin for `s = 0`).
pub fn segment_start(traj: &Trajectory, s: usize) -> Pose2 {
    if s == 0 {
        Pose2::IDENTITY
    } else {
        traj.poses[POSES_PER_SEGMENT * s - 1]
    }
}

/// Cuts a trajectory into its S segments (each in the frame of its true start pose).
pub fn split(traj: &Trajectory) -> Result<[Segment; SEGMENTS], TrajectoryError> {
    check_trajectory(traj)?;
    Ok(std::array::from_fn(|s| {
        let start = segment_start(traj, s);
        Segment { poses: std::array::from_fn(|k| start.relative(traj.poses[POSES_PER_SEGMENT * s + k])) }
    }))
}

/// Places a segment after `start`: its poses in the parent frame. The one composition rule that decoding and
/// encoding share, so that both compute bit-identical poses.
pub fn place(start: Pose2, segment: &Segment) -> [Pose2; POSES_PER_SEGMENT] {
    segment.poses.map(|p| start.compose(p))
}

/// Composes segments into an ego-local trajectory (0.5 s interval).
pub fn compose(segments: &[Segment]) -> Trajectory {
    let mut start = Pose2::IDENTITY;
    let mut poses = Vec::with_capacity(segments.len() * POSES_PER_SEGMENT);
    for seg in segments {
        let placed = place(start, seg);
        poses.extend_from_slice(&placed);
        start = placed[POSES_PER_SEGMENT - 1];
    }
    Trajectory::new(poses, TRAJECTORY_INTERVAL_S)
}

/// Squared pose error used by the encoder: squared position distance plus `heading_weight` × squared wrapped
/// heading difference (m²).
pub fn pose_cost(a: Pose2, b: Pose2, heading_weight: f64) -> f64 {
    let dx = a.x - b.x;
    let dy = a.y - b.y;
    let dh = normalize_angle(a.heading - b.heading);
    dx * dx + dy * dy + heading_weight * dh * dh
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(speed: f64, yaw_rate: f64) -> Trajectory {
        let poses = (1..=8)
            .map(|i| {
                let t = 0.5 * i as f64;
                let h = yaw_rate * t;
                if yaw_rate.abs() < 1e-12 {
                    Pose2::new(speed * t, 0.0, 0.0)
                } else {
                    let r = speed / yaw_rate;
                    Pose2::new(r * h.sin(), r * (1.0 - h.cos()), h)
                }
            })
            .collect();
        Trajectory::new(poses, 0.5)
    }

    #[test]
    fn split_then_compose_is_the_identity() {
        let t = arc(8.0, 0.3);
        let segs = split(&t).expect("valid trajectory");
        // On a circular arc every 1 s segment has the same local shape.
        for s in &segs[1..] {
            assert!((s.poses[1].x - segs[0].poses[1].x).abs() < 1e-9);
            assert!((s.poses[1].heading - 0.3).abs() < 1e-12);
        }
        let back = compose(&segs);
        for (a, b) in back.poses.iter().zip(&t.poses) {
            assert!(a.position().distance(b.position()) < 1e-12);
            assert!((a.heading - b.heading).abs() < 1e-12);
        }
    }

    #[test]
    fn path_length_and_shape_of_a_straight_segment() {
        let segs = split(&arc(10.0, 0.0)).expect("valid");
        assert!((segs[2].path_length() - 10.0).abs() < 1e-12);
        let shape = segs[2].shape().expect("moving");
        assert!((shape.poses[0].x - 0.5).abs() < 1e-12 && (shape.poses[1].x - 1.0).abs() < 1e-12);
        assert!((shape.scaled(10.0).poses[1].x - 10.0).abs() < 1e-12);
        assert!(split(&arc(0.0, 0.0)).expect("valid")[0].shape().is_none());
    }

    #[test]
    fn bad_trajectories_are_refused() {
        let mut t = arc(5.0, 0.0);
        t.poses.pop();
        assert_eq!(split(&t).unwrap_err(), TrajectoryError::WrongLength { found: 7, expected: 8 });
        let mut t = arc(5.0, 0.0);
        t.poses[3].y = f64::NAN;
        assert_eq!(split(&t).unwrap_err(), TrajectoryError::NotFinite { pose: 3 });
        let mut t = arc(5.0, 0.0);
        t.interval_s = 0.1;
        assert!(matches!(split(&t).unwrap_err(), TrajectoryError::WrongInterval { .. }));
    }
}
