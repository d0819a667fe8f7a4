//! The frozen action codebook: N scale levels (metres of path length per segment) and K normalized segment
//! shapes. Token pair (q, c) decodes to the segment `scales[q] × shapes[c]`; the S segments compose into the
//! trajectory.
//!
//! Encoding is closed-loop: segment s is quantized against the expert poses *as seen from the decoded end of
//! segment s − 1*, so quantization errors do not accumulate along the horizon, and a small beam search over
//! the S segments minimizes the total squared pose error of the decoded trajectory. For each code the best
//! scale is a closed-form least-squares value rounded to its neighbouring levels, so one segment costs O(K).

use crate::error::{CodebookError, DecodeError, TrajectoryError};
use crate::segment::{check_trajectory, place, pose_cost, Segment, Shape, POSES_PER_SEGMENT, SEGMENTS};
use crate::vocab::{ActionTokens, SegmentToken};
use drivestack_scene::trajectory::TRAJECTORY_INTERVAL_S;
use drivestack_scene::{Pose2, Trajectory};

/// Default weight of the squared heading error in the encoder's cost (m² per rad²).
pub const DEFAULT_HEADING_WEIGHT: f64 = 1.0;
/// Default beam width of the encoder.
pub const DEFAULT_BEAM_WIDTH: usize = 8;
/// Shapes must differ by more than this (max-abs over their 6 numbers) so that decoding is injective.
pub const MIN_SHAPE_SEPARATION: f64 = 1e-9;

/// Scale levels and shapes, validated: levels finite, positive, strictly increasing; shapes finite, of unit
/// path length, pairwise distinct. Those conditions make (q, c) ↦ segment injective, which is what makes
/// `encode(decode(t)) == t` hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Codebook {
    scales: Vec<f64>,
    shapes: Vec<Shape>,
    heading_weight: f64,
    beam_width: usize,
}

impl Codebook {
    /// A codebook from its parts, with the default encoder settings.
    pub fn new(scales: Vec<f64>, shapes: Vec<Shape>) -> Result<Codebook, CodebookError> {
        Codebook::with_encoder(scales, shapes, DEFAULT_HEADING_WEIGHT, DEFAULT_BEAM_WIDTH)
    }

    /// A codebook with explicit encoder settings (heading weight in m²/rad², beam width ≥ 1).
    pub fn with_encoder(
        scales: Vec<f64>,
        shapes: Vec<Shape>,
        heading_weight: f64,
        beam_width: usize,
    ) -> Result<Codebook, CodebookError> {
        let invalid = |m: String| Err(CodebookError::Invalid(m));
        if scales.is_empty() || shapes.is_empty() {
            return invalid(format!("needs scales and shapes (has {} and {})", scales.len(), shapes.len()));
        }
        if u32::try_from(scales.len()).is_err() || u32::try_from(shapes.len()).is_err() {
            return invalid("too many scales or shapes".into());
        }
        if let Some(i) = scales.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return invalid(format!("scale {i} is {} (must be finite and positive)", scales[i]));
        }
        if let Some(i) = scales.windows(2).position(|w| w[1] <= w[0]) {
            return invalid(format!("scales {i} and {} are not strictly increasing", i + 1));
        }
        for (i, s) in shapes.iter().enumerate() {
            if !s.to_array().iter().all(|v| v.is_finite()) {
                return invalid(format!("shape {i} is not finite"));
            }
            if (s.path_length() - 1.0).abs() > 1e-6 {
                return invalid(format!("shape {i} has path length {} (must be 1)", s.path_length()));
            }
            if s.poses.iter().any(|p| p.heading.abs() > std::f64::consts::PI) {
                return invalid(format!("shape {i} has a heading outside [−π, π]"));
            }
        }
        if let Some((i, j)) = closest_duplicate(&shapes) {
            return invalid(format!("shapes {i} and {j} are identical"));
        }
        if !(heading_weight.is_finite() && heading_weight >= 0.0) {
            return invalid(format!("heading weight {heading_weight} must be finite and non-negative"));
        }
        if beam_width == 0 {
            return invalid("beam width must be at least 1".into());
        }
        Ok(Codebook { scales, shapes, heading_weight, beam_width })
    }

    /// Number of scale levels (N).
    pub fn num_scales(&self) -> usize {
        self.scales.len()
    }

    /// Number of shape codes (K).
    pub fn num_codes(&self) -> usize {
        self.shapes.len()
    }

    pub fn scales(&self) -> &[f64] {
        &self.scales
    }

    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    pub fn heading_weight(&self) -> f64 {
        self.heading_weight
    }

    pub fn beam_width(&self) -> usize {
        self.beam_width
    }

    /// The segment of a token pair; `None` when an index is outside the codebook.
    pub fn segment(&self, t: SegmentToken) -> Option<Segment> {
        let scale = *self.scales.get(t.scale as usize)?;
        Some(self.shapes.get(t.code as usize)?.scaled(scale))
    }

    /// Decodes S token pairs into an ego-local trajectory of 8 poses at 0.5 s.
    pub fn decode(&self, tokens: &ActionTokens) -> Result<Trajectory, DecodeError> {
        let mut start = Pose2::IDENTITY;
        let mut poses = Vec::with_capacity(SEGMENTS * POSES_PER_SEGMENT);
        for (segment, &t) in tokens.iter().enumerate() {
            let seg = self.segment(t).ok_or(DecodeError::OutOfCodebook {
                segment,
                scale: t.scale,
                code: t.code,
                scales: self.num_scales(),
                codes: self.num_codes(),
            })?;
            let placed = place(start, &seg);
            poses.extend_from_slice(&placed);
            start = placed[POSES_PER_SEGMENT - 1];
        }
        Ok(Trajectory::new(poses, TRAJECTORY_INTERVAL_S))
    }

    /// Encodes a NAVSIM trajectory (8 ego-local poses at 0.5 s) into S token pairs, minimizing the total
    /// squared pose error of the decoded trajectory with a closed-loop beam search.
    pub fn encode(&self, traj: &Trajectory) -> Result<ActionTokens, TrajectoryError> {
        check_trajectory(traj)?;
        #[derive(Clone)]
        struct Beam {
            cost: f64,
            end: Pose2,
            tokens: Vec<SegmentToken>,
        }
        let mut beams = vec![Beam { cost: 0.0, end: Pose2::IDENTITY, tokens: Vec::with_capacity(SEGMENTS) }];
        for s in 0..SEGMENTS {
            let targets: [Pose2; POSES_PER_SEGMENT] = std::array::from_fn(|k| traj.poses[POSES_PER_SEGMENT * s + k]);
            let mut candidates: Vec<(f64, usize, SegmentToken)> = Vec::new();
            for (b, beam) in beams.iter().enumerate() {
                // Targets in the frame of this beam's decoded start pose.
                let local = targets.map(|p| beam.end.relative(p));
                for (t, cost) in self.best_per_code(&local) {
                    candidates.push((beam.cost + cost, b, t));
                }
            }
            candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            candidates.truncate(self.beam_width);
            beams = candidates
                .into_iter()
                .map(|(cost, b, t)| {
                    let seg = self.segment(t).expect("candidate indices come from the codebook");
                    let end = place(beams[b].end, &seg)[POSES_PER_SEGMENT - 1];
                    let mut tokens = beams[b].tokens.clone();
                    tokens.push(t);
                    Beam { cost, end, tokens }
                })
                .collect();
        }
        let best = &beams[0];
        Ok(std::array::from_fn(|s| best.tokens[s]))
    }

    /// For each code, the best scale level for the local targets and the segment cost.
    fn best_per_code(&self, local: &[Pose2; POSES_PER_SEGMENT]) -> impl Iterator<Item = (SegmentToken, f64)> + '_ {
        let local = *local;
        self.shapes.iter().enumerate().map(move |(c, shape)| {
            // Least-squares scale of the shape's positions onto the targets, then its neighbouring levels.
            let (mut num, mut den) = (0.0, 0.0);
            for (a, t) in shape.poses.iter().zip(&local) {
                num += a.x * t.x + a.y * t.y;
                den += a.x * a.x + a.y * a.y;
            }
            let s_star = if den > 0.0 { num / den } else { 0.0 };
            let i = self.scales.partition_point(|&v| v < s_star);
            let lo = i.saturating_sub(1);
            let hi = (i + 1).min(self.scales.len() - 1);
            let mut best = (u32::MAX, f64::INFINITY);
            for q in lo..=hi {
                let seg = shape.scaled(self.scales[q]);
                let cost: f64 = seg.poses.iter().zip(&local).map(|(&p, &t)| pose_cost(p, t, self.heading_weight)).sum();
                if cost < best.1 {
                    best = (q as u32, cost);
                }
            }
            (SegmentToken { scale: best.0, code: c as u32 }, best.1)
        })
    }

    /// Round trip of a trajectory: decode(encode(traj)).
    pub fn reconstruct(&self, traj: &Trajectory) -> Result<Trajectory, TrajectoryError> {
        let tokens = self.encode(traj)?;
        Ok(self.decode(&tokens).expect("encoded indices come from the codebook"))
    }
}

/// The first pair of shapes closer than [`MIN_SHAPE_SEPARATION`], if any (sorted sweep on the first number).
fn closest_duplicate(shapes: &[Shape]) -> Option<(usize, usize)> {
    let arrays: Vec<[f64; 6]> = shapes.iter().map(Shape::to_array).collect();
    let mut order: Vec<usize> = (0..shapes.len()).collect();
    order.sort_by(|&a, &b| arrays[a][0].total_cmp(&arrays[b][0]));
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if arrays[j][0] - arrays[i][0] > MIN_SHAPE_SEPARATION {
                break;
            }
            let d = arrays[i].iter().zip(&arrays[j]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            if d <= MIN_SHAPE_SEPARATION {
                return Some((i.min(j), i.max(j)));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::split;

    fn toy() -> Codebook {
        let shapes = vec![
            Shape::STRAIGHT,
            // A gentle left arc of unit length.
            unit(Segment { poses: [Pose2::new(0.5, 0.02, 0.08), Pose2::new(0.99, 0.08, 0.16)] }),
            unit(Segment { poses: [Pose2::new(0.5, -0.02, -0.08), Pose2::new(0.99, -0.08, -0.16)] }),
        ];
        Codebook::new(vec![0.5, 1.0, 2.0, 3.8, 4.0, 8.0], shapes).expect("valid toy codebook")
    }

    fn unit(s: Segment) -> Shape {
        s.shape().expect("moving")
    }

    #[test]
    fn decode_composes_scaled_shapes() {
        let cb = toy();
        let t = [SegmentToken { scale: 4, code: 0 }; 4];
        let traj = cb.decode(&t).expect("valid");
        assert_eq!(traj.poses.len(), 8);
        assert!((traj.poses[7].x - 16.0).abs() < 1e-12 && traj.poses[7].y.abs() < 1e-12);
        assert!((traj.poses[0].x - 2.0).abs() < 1e-12);
        let bad = [SegmentToken { scale: 6, code: 0 }; 4];
        assert!(matches!(cb.decode(&bad), Err(DecodeError::OutOfCodebook { segment: 0, scale: 6, .. })));
    }

    #[test]
    fn encode_inverts_decode_and_closes_the_loop() {
        let cb = toy();
        let t = [
            SegmentToken { scale: 2, code: 1 },
            SegmentToken { scale: 3, code: 1 },
            SegmentToken { scale: 5, code: 0 },
            SegmentToken { scale: 1, code: 2 },
        ];
        let traj = cb.decode(&t).expect("valid");
        assert_eq!(cb.encode(&traj).expect("valid"), t);
        // A straight 3.9 m/s drive between the 3.8 m and 4 m levels: the closed loop alternates them, so the error
        // does not pile up along the segments (open loop, 4 m each time, would end 0.4 m long).
        let poses = (1..=8).map(|i| Pose2::new(1.95 * i as f64, 0.0, 0.0)).collect();
        let straight = Trajectory::new(poses, 0.5);
        let rec = cb.reconstruct(&straight).expect("valid");
        let (ade, fde) = rec.displacement_errors(&straight);
        assert!(fde <= 0.1 + 1e-9, "closed loop keeps the final error within one level step: {fde}");
        assert!(ade < 0.1, "{ade}");
        assert!(split(&rec).is_ok());
    }

    #[test]
    fn invalid_parts_are_refused() {
        assert!(Codebook::new(vec![], vec![Shape::STRAIGHT]).is_err());
        assert!(Codebook::new(vec![1.0, 1.0], vec![Shape::STRAIGHT]).is_err());
        assert!(Codebook::new(vec![0.0, 1.0], vec![Shape::STRAIGHT]).is_err());
        assert!(Codebook::new(vec![1.0], vec![Shape::STRAIGHT, Shape::STRAIGHT]).is_err());
        let long = Shape { poses: [Pose2::new(1.0, 0.0, 0.0), Pose2::new(2.0, 0.0, 0.0)] };
        assert!(Codebook::new(vec![1.0], vec![long]).is_err());
        assert!(Codebook::with_encoder(vec![1.0], vec![Shape::STRAIGHT], 1.0, 0).is_err());
    }
}
