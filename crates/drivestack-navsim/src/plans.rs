//! The three reference plans navsim's evaluation scores on a scene: the human agent's, the constant-velocity
//! agent's and the PDM-Closed reference of a metric cache, as ego-local trajectories of 8 poses at 0.5 s.

use crate::error::{NavsimError, Result};
use crate::scene::NavsimScene;
use drivestack_pdm::MetricCache;

/// navsim's `HumanAgent`: `scene.get_future_trajectory(8)`.
pub fn human_plan(scene: &NavsimScene) -> Vec<[f64; 3]> {
    scene.future_trajectory(Some(8))
}

/// navsim's `ConstantVelocityAgent`: the current speed along x, poses cast to float32. The speed is numpy's
/// `(v**2).sum(-1) ** 0.5` on the float32 body velocity: squares and sum in float32, the power in float64
/// (a float32 scalar to a Python float's power is float64 in numpy 1.x); that decides float32 rounding ties.
pub fn constant_velocity_plan(scene: &NavsimScene) -> Vec<[f64; 3]> {
    let v = scene.agent_input().last().map(|s| s.velocity).unwrap_or([0.0; 2]);
    let sum_sq: f32 = v[0] * v[0] + v[1] * v[1];
    let speed = (sum_sq as f64).sqrt();
    (0..8).map(|i| [((i + 1) as f64 * 0.5 * speed) as f32 as f64, 0.0, 0.0]).collect()
}

/// nuPlan's `absolute_to_relative_poses` for one pose: `origin⁻¹ · pose` in homogeneous matrices, the heading
/// read back with `atan2`.
pub fn matrix_relative(origin: [f64; 3], pose: [f64; 3]) -> [f64; 3] {
    let (so, co) = origin[2].sin_cos();
    let (sp, cp) = pose[2].sin_cos();
    // origin⁻¹ = [[c, s, -(c x + s y)], [-s, c, s x - c y]]
    let tx = -(co * origin[0] + so * origin[1]);
    let ty = so * origin[0] - co * origin[1];
    let m00 = co * cp + so * sp;
    let m10 = -so * cp + co * sp;
    let x = co * pose[0] + so * pose[1] + tx;
    let y = -so * pose[0] + co * pose[1] + ty;
    [x, y, m10.atan2(m00)]
}

/// The PDM-Closed plan of a metric cache: its reference sampled at 0.5 … 4.0 s, relative to the ego state.
/// Errors (naming the missing time) when the reference lacks one of the 8 sample times.
pub fn pdm_closed_plan(cache: &MetricCache) -> Result<Vec<[f64; 3]>> {
    let origin = [cache.ego.x, cache.ego.y, cache.ego.heading];
    (1..=8)
        .map(|k| {
            let t = k as f64 * 0.5;
            cache.pdm_reference_at(t).map(|s| matrix_relative(origin, [s[1], s[2], s[3]])).ok_or_else(|| {
                NavsimError::Plan {
                    plan: "PDM-Closed",
                    message: format!("the metric cache's reference has no state at t = {t} s (t0 {} us)", cache.t0_us),
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_relative_inverts_the_origin() {
        let origin = [10.0, -4.0, std::f64::consts::FRAC_PI_2];
        // One metre ahead of an ego facing +y is (0, 1) + origin in the global frame.
        let p = matrix_relative(origin, [10.0, -3.0, std::f64::consts::PI]);
        assert!((p[0] - 1.0).abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?}");
        assert!((p[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{p:?}");
    }
}
