//! Reconstruction error of a codebook: ADE / FDE (m) of decode(encode(expert)) against the expert.

use crate::codebook::Codebook;
use crate::error::TrajectoryError;
use drivestack_scene::Trajectory;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Summary of reconstruction errors over a set of trajectories.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReconstructionStats {
    pub trajectories: usize,
    /// Mean over trajectories of the average displacement error (m).
    pub ade: f64,
    /// Mean final displacement error (m).
    pub fde: f64,
    /// 95th percentile of the per-trajectory ADE (m).
    pub ade_p95: f64,
    /// Largest per-trajectory FDE (m).
    pub fde_max: f64,
    /// Mean absolute heading error over all poses (rad).
    pub heading_error: f64,
}

/// Per-trajectory (ADE, FDE, mean |heading error|) of the round trip, in input order.
pub fn reconstruction_errors(cb: &Codebook, trajs: &[Trajectory]) -> Result<Vec<(f64, f64, f64)>, TrajectoryError> {
    trajs
        .par_iter()
        .map(|t| {
            let r = cb.reconstruct(t)?;
            let (ade, fde) = r.displacement_errors(t);
            let n = t.poses.len().max(1) as f64;
            let h = r
                .poses
                .iter()
                .zip(&t.poses)
                .map(|(a, b)| drivestack_scene::geom::normalize_angle(a.heading - b.heading).abs())
                .sum::<f64>()
                / n;
            Ok((ade, fde, h))
        })
        .collect()
}

/// Summarizes [`reconstruction_errors`]; all zero for no trajectory.
pub fn reconstruction_stats(cb: &Codebook, trajs: &[Trajectory]) -> Result<ReconstructionStats, TrajectoryError> {
    let errs = reconstruction_errors(cb, trajs)?;
    let n = errs.len();
    if n == 0 {
        return Ok(ReconstructionStats {
            trajectories: 0,
            ade: 0.0,
            fde: 0.0,
            ade_p95: 0.0,
            fde_max: 0.0,
            heading_error: 0.0,
        });
    }
    let mean = |f: fn(&(f64, f64, f64)) -> f64| errs.iter().map(f).sum::<f64>() / n as f64;
    let mut ades: Vec<f64> = errs.iter().map(|e| e.0).collect();
    ades.sort_by(f64::total_cmp);
    let p95 = ades[((n as f64 * 0.95).ceil() as usize).clamp(1, n) - 1];
    Ok(ReconstructionStats {
        trajectories: n,
        ade: mean(|e| e.0),
        fde: mean(|e| e.1),
        ade_p95: p95,
        fde_max: errs.iter().map(|e| e.1).fold(0.0, f64::max),
        heading_error: mean(|e| e.2),
    })
}
