//! The critic's losses (paper §3.5; TRAINING.md §3).
//!
//! * Score head: `L_s = mean SmoothL1(ŝ − s̃) − λ_rank · mean_scenes g·log σ((ŝ_b − ŝ_w)/T_r)`, with `b` and `w`
//!   the best and worst candidates of the scene by target score `s̃` and the gap weight `g = clip(s̃_b − s̃_w, 0, 1)`:
//!   the regression keeps scores calibrated, the rank term makes the head order the candidates of one scene, most
//!   where their true scores differ most. λ_rank = 1, T_r = 0.5.
//! * Refinement head: `L_r = mean SmoothL1(τ_ref − τ_best)` from the second-best candidate τ_0.
//!
//! SmoothL1 is PyTorch's with β = 1: `0.5·x²` for `|x| < 1`, `|x| − 0.5` beyond.

use burn::tensor::{activation, Int, Tensor, TensorData};

use crate::error::{ModelError, Result};

/// λ_rank.
pub const RANK_WEIGHT: f64 = 1.0;
/// T_r.
pub const RANK_TEMPERATURE: f64 = 0.5;

/// Elementwise SmoothL1 (β = 1) of `x`.
pub fn smooth_l1<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let a = x.abs();
    let quad = a.clone().clamp_max(1.0);
    quad.clone().powf_scalar(2.0).mul_scalar(0.5) + (a - quad)
}

/// The best and worst candidate of each scene by target, with the gap weight `g`; `None` for a scene whose
/// candidates all score alike (it gets no rank term).
pub fn rank_pairs(targets: &[Vec<f32>]) -> Vec<Option<(usize, usize, f32)>> {
    targets
        .iter()
        .map(|t| {
            let best = (0..t.len()).max_by(|&a, &b| t[a].total_cmp(&t[b]).then(b.cmp(&a)))?;
            let worst = (0..t.len()).min_by(|&a, &b| t[a].total_cmp(&t[b]).then(a.cmp(&b)))?;
            let gap = (t[best] - t[worst]).clamp(0.0, 1.0);
            (best != worst && gap > 0.0).then_some((best, worst, gap))
        })
        .collect()
}

/// `L_s` for predicted scores `[B, K]` against targets (`B` scenes of `K` candidates, host values in [0, 1]),
/// with rank weight `lambda` and temperature `temperature`: a one-element tensor that carries the gradient.
pub fn score_loss(pred: Tensor<2>, targets: &[Vec<f32>], lambda: f64, temperature: f64) -> Result<Tensor<1>> {
    let [b, k] = pred.dims();
    if targets.len() != b || targets.iter().any(|t| t.len() != k) {
        return Err(ModelError::Input(format!("score loss: {b} scenes of {k} candidates, targets do not match")));
    }
    if let Some(v) = targets.iter().flatten().find(|v| !v.is_finite()) {
        return Err(ModelError::Input(format!("score loss: a target score is {v}")));
    }
    let device = pred.device();
    let flat: Vec<f32> = targets.iter().flatten().copied().collect();
    let target = Tensor::<2>::from_data(TensorData::new(flat, [b, k]), &device);
    let regression = smooth_l1(pred.clone() - target).mean();
    // (flat index of the best, of the worst, gap) for every scene that has a pair.
    let pairs: Vec<(i64, i64, f32)> = rank_pairs(targets)
        .into_iter()
        .enumerate()
        .filter_map(|(s, p)| p.map(|(bi, wi, g)| ((s * k + bi) as i64, (s * k + wi) as i64, g)))
        .collect();
    if pairs.is_empty() || lambda == 0.0 {
        return Ok(regression);
    }
    let n = pairs.len();
    let flat_pred = pred.reshape([b * k]);
    let ids = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v, [n]), &device);
    let best = flat_pred.clone().select(0, ids(pairs.iter().map(|p| p.0).collect()));
    let worst = flat_pred.select(0, ids(pairs.iter().map(|p| p.1).collect()));
    let gaps = Tensor::<1>::from_data(TensorData::new(pairs.iter().map(|p| p.2).collect::<Vec<_>>(), [n]), &device);
    // Averaged over all B scenes: a scene without a pair contributes zero.
    let rank = (activation::log_sigmoid((best - worst).div_scalar(temperature)) * gaps).sum().div_scalar(b as f64);
    Ok(regression - rank.mul_scalar(lambda))
}

/// `L_r`: SmoothL1 between refined and target trajectories `[B, poses, 3]`, averaged over every value.
pub fn refine_loss(refined: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    smooth_l1(refined - target).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::HostTensor;

    fn t2(v: Vec<f32>, shape: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, shape), &crate::cpu_device())
    }

    fn scalar(t: Tensor<1>) -> f64 {
        HostTensor::from_tensor(t).data[0] as f64
    }

    #[test]
    fn smooth_l1_is_quadratic_inside_one_and_linear_outside() {
        let x =
            Tensor::<1>::from_data(TensorData::new(vec![-3.0f32, -0.5, 0.0, 0.4, 1.0, 2.5], [6]), &crate::cpu_device());
        let got = HostTensor::from_tensor(smooth_l1(x)).data;
        let want = [2.5f32, 0.125, 0.0, 0.08, 0.5, 2.0];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?}");
        }
    }

    #[test]
    fn the_score_loss_matches_a_hand_computed_scene() {
        // Scene 1: best 0 (0.9), worst 1 (0.2), g = 0.7, (0.8 - 0.3) / 0.5 = 1:
        //   rank = -0.7 · log σ(1) = 0.7 · ln(1 + e^-1) = 0.219283.
        // Scene 2: every candidate scores alike: no rank term (but its regression counts).
        //   regression over 6 values: |Δ| = 0.1, 0.1, 0.1, 0, 0.2, 0.4 -> 0.5·Σx² / 6 = 0.5·0.23 / 6.
        let pred = t2(vec![0.8, 0.3, 0.5, 0.5, 0.7, 0.1], [2, 3]);
        let targets = vec![vec![0.9, 0.2, 0.6], vec![0.5, 0.5, 0.5]];
        let got = scalar(score_loss(pred.clone(), &targets, 1.0, 0.5).expect("loss"));
        let regression = 0.5 * (0.01 * 3.0 + 0.04 + 0.16) / 6.0;
        let rank = 0.7 * (1.0 + (-1.0f64).exp()).ln() / 2.0;
        assert!((got - (regression + rank)).abs() < 1e-6, "{got} vs {}", regression + rank);
        // λ = 0 leaves the regression; a larger gap weighs the pair more.
        let reg_only = scalar(score_loss(pred.clone(), &targets, 0.0, 0.5).expect("loss"));
        assert!((reg_only - regression).abs() < 1e-6);
        let pairs = rank_pairs(&targets);
        assert!(matches!(pairs[0], Some((0, 1, g)) if (g - 0.7).abs() < 1e-6), "{pairs:?}");
        assert_eq!(pairs[1], None);
        // A misordered pair costs more than a well-ordered one.
        let swapped = t2(vec![0.3, 0.8, 0.5, 0.5, 0.7, 0.1], [2, 3]);
        assert!(scalar(score_loss(swapped, &targets, 1.0, 0.5).expect("loss")) > got);
        assert!(score_loss(pred, &targets[..1], 1.0, 0.5).is_err());
    }

    #[test]
    fn the_rank_gradient_raises_the_best_and_lowers_the_worst() {
        let device = crate::cpu_device().autodiff();
        let pred = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.5, 0.5], [1, 3]), &device).require_grad();
        // The regression pulls each score towards its target; the rank term moves only the best and the worst.
        let targets = vec![vec![1.0, 0.0, 0.5]];
        let loss = score_loss(pred.clone(), &targets, 1.0, 0.5).expect("loss");
        let grads = loss.backward();
        let g = HostTensor::from_tensor(pred.grad(&grads).expect("a gradient")).data;
        // d/dŝ_b of -g·log σ((ŝ_b - ŝ_w)/T) at equal scores = -g·0.5/T = -1, plus the regression's -0.5/3.
        assert!((g[0] - (-1.0 - 0.5 / 3.0)).abs() < 1e-5, "{g:?}");
        assert!((g[1] - (1.0 + 0.5 / 3.0)).abs() < 1e-5, "{g:?}");
        assert!(g[2].abs() < 1e-6, "{g:?}");
    }
}
