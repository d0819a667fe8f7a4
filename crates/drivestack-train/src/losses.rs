//! The stage-1 loss of the paper (§3.3):
//! `L_SFT = CE_r + λ_meta·CE_m + λ_mask·L_mask + λ_attn·L_attn`.
//!
//! The paired pass puts every sample in two batch rows, the real front image (r, even rows) and its rasterized
//! teacher (m, odd rows), everything else shared. CE_r and CE_m are the action-token cross-entropy of the two
//! rows against the same targets. The alignment terms pull the real pass towards the teacher pass and never the
//! other way: every teacher-side tensor is detached (stop-gradient, `sg`).
//!
//! - `L_mask` (masked camera-token MSE): per merged camera token k, `p̄_k` is the mean pixel of the teacher's
//!   patch in [−1, 1]; `w_k = clip(((p̄_k + 1)/2)/τ, 0, 1)^γ`, and
//!   `L_mask = Σ_k w_k‖z_r,k − sg(z_m,k)‖² / (Σ_k w_k + ε)` over the camera-token embeddings after the merger.
//!   Dark teacher patches (empty road, sky) weigh little; drawn objects and lanes weigh fully. By default the
//!   tokens are compared as directions, `z/‖z‖` (`TokenNorm`: a from-scratch tower otherwise meets the MSE by
//!   shrinking its tokens, which the decoder's RMSNorm undoes).
//! - `L_attn` (action-to-vision attention distillation): for the chosen decoder layers ℓ, the attention of the
//!   supervised action queries averaged over heads and queries and restricted to camera keys, normalised to sum
//!   1 (`p_ℓ`), sharpened `p̃ = softmax(log(p + ε)/T_a)`; `L_attn = mean_ℓ KL(sg(p̃_m,ℓ) ‖ p̃_r,ℓ)`.

use drivestack_model::actor::ChwImage;
use drivestack_model::burn::tensor::{activation, Tensor, TensorData};

use crate::error::TrainError;

/// The ε of `L_mask`'s denominator and of the attention logarithm.
pub const EPS: f32 = 1e-8;

/// `p̄_k` of every merged camera token of `img`: the mean over the token's `block × block` pixels (block =
/// patch × spatial merge) and the 3 channels of the pixel value mapped to [−1, 1] as the vision tower normalises
/// it (`x/127.5 − 1`). Tokens in the vision tower's merge-block order: row-major over the block grid.
pub fn teacher_token_means(img: &ChwImage, block: usize) -> Result<Vec<f32>, TrainError> {
    let (w, h) = (img.width, img.height);
    if block == 0 || !w.is_multiple_of(block) || !h.is_multiple_of(block) || img.data.len() != 3 * w * h {
        return Err(TrainError::Input(format!(
            "teacher image {w}×{h} ({} bytes) does not split into {block}×{block} camera-token blocks",
            img.data.len()
        )));
    }
    let (rows, cols) = (h / block, w / block);
    let mut sums = vec![0.0f64; rows * cols];
    for c in 0..3 {
        let plane = &img.data[c * w * h..(c + 1) * w * h];
        for y in 0..h {
            let row = &plane[y * w..(y + 1) * w];
            for (x, &v) in row.iter().enumerate() {
                sums[(y / block) * cols + x / block] += v as f64 / 127.5 - 1.0;
            }
        }
    }
    let n = (3 * block * block) as f64;
    Ok(sums.into_iter().map(|s| (s / n) as f32).collect())
}

/// The mask weights `w_k = clip(((p̄_k + 1)/2)/τ, 0, 1)^γ` (paper §3.3; τ = 0.2, γ = 2 by default).
pub fn mask_weights(means: &[f32], tau: f32, gamma: f32) -> Vec<f32> {
    means.iter().map(|&p| (((p + 1.0) / 2.0) / tau).clamp(0.0, 1.0).powf(gamma)).collect()
}

/// `L_mask` of each sample, averaged over the samples: `z_r`, `z_m` are `[n, N, D]` camera-token embeddings of
/// the real and teacher passes, `weights` `n × N` mask weights (all ones: the unmasked MSE of Table VI row (e)).
/// `z_m` is detached here.
pub fn masked_mse(z_r: Tensor<3>, z_m: Tensor<3>, weights: &[Vec<f32>]) -> Result<Tensor<1>, TrainError> {
    let [n, k, _] = z_r.dims();
    if z_m.dims() != z_r.dims() || weights.len() != n || weights.iter().any(|w| w.len() != k) {
        return Err(TrainError::Input(format!(
            "L_mask: embeddings {:?} and {:?} with {} weight rows of {:?} tokens",
            z_r.dims(),
            z_m.dims(),
            weights.len(),
            weights.iter().map(Vec::len).collect::<Vec<_>>()
        )));
    }
    let device = z_r.device();
    let flat: Vec<f32> = weights.iter().flatten().copied().collect();
    let w = Tensor::<2>::from_data(TensorData::new(flat, [n, k]), &device);
    let sq = (z_r - z_m.detach()).powi_scalar(2).sum_dim(2).reshape([n, k]);
    let num = (sq * w.clone()).sum_dim(1).reshape([n]);
    let den = w.sum_dim(1).reshape([n]).add_scalar(EPS);
    Ok((num / den).mean().reshape([1]))
}

/// Each token of `z` `[n, N, D]` divided by its L2 norm over D (`TokenNorm::Unit`); a zero token stays zero.
pub fn unit_tokens(z: Tensor<3>) -> Tensor<3> {
    let norm = z.clone().powi_scalar(2).sum_dim(2).sqrt().add_scalar(EPS);
    z / norm
}

/// How much the camera tokens `[n, N, D]` depend on the image: the mean over token positions of the squared
/// distance (summed over D, the units of `L_mask`) of each sample's token from the batch mean at that position,
/// averaged over the `n` samples; `None` for fewer than 2 samples. A diagnostic, detached: an `L_mask` near 0 means
/// alignment only while this stays well above it; both near 0 means the tower's output no longer depends on its
/// image (collapse, the trivial minimiser of the MSE when real and teacher share the weights).
pub fn token_spread(z: Tensor<3>) -> Option<Tensor<1>> {
    let [n, k, _] = z.dims();
    if n < 2 || k == 0 {
        return None;
    }
    let z = z.detach();
    let mean = z.clone().mean_dim(0);
    Some((z - mean).powi_scalar(2).sum_dim(2).mean().reshape([1]))
}

/// `p_ℓ` of each row: the camera-key attention `[B, heads, queries, N_cam]` averaged over heads and queries and
/// normalised to sum 1, `[B, N_cam]`.
pub fn camera_attention(camera_probs: Tensor<4>) -> Tensor<2> {
    let [b, _, _, k] = camera_probs.dims();
    let p = camera_probs.mean_dim(1).mean_dim(2).reshape([b, k]);
    let total = p.clone().sum_dim(1).add_scalar(EPS);
    p / total
}

/// `log p̃ = log softmax(log(p + ε)/T_a)` along the last axis.
pub fn sharpened_log(p: Tensor<2>, t_a: f32) -> Tensor<2> {
    activation::log_softmax(p.add_scalar(EPS).log().div_scalar(t_a), 1)
}

/// `KL(sg(p̃_m) ‖ p̃_r)` of one layer, averaged over the samples: `p_r`, `p_m` are `[n, N_cam]` camera
/// attentions ([`camera_attention`]) of the real and teacher rows. `p_m` is detached here.
pub fn attention_kl(p_r: Tensor<2>, p_m: Tensor<2>, t_a: f32) -> Tensor<1> {
    let [n, _] = p_r.dims();
    let log_m = sharpened_log(p_m.detach(), t_a);
    let log_r = sharpened_log(p_r, t_a);
    let kl = (log_m.clone().exp() * (log_m - log_r)).sum_dim(1).reshape([n]);
    kl.mean().reshape([1])
}

/// The rows `start, start + step, …` of `t` along axis 0 (the real rows of a paired batch: start 0, step 2).
pub fn rows<const D: usize>(t: Tensor<D>, start: usize, step: usize) -> Tensor<D> {
    let b = t.dims()[0];
    let idx: Vec<i64> = (start..b).step_by(step.max(1)).map(|i| i as i64).collect();
    let n = idx.len();
    let device = t.device();
    t.select(0, Tensor::<1, drivestack_model::burn::tensor::Int>::from_data(TensorData::new(idx, [n]), &device))
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_model::cpu_device;

    #[test]
    fn token_spread_is_the_mean_squared_distance_from_the_batch_mean() {
        let d = cpu_device();
        // Two samples, two positions, D = 2: position 0 differs by (2, 0) between the samples, position 1 agrees.
        let z = Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 1.0, 5.0, 5.0, 2.0, 1.0, 5.0, 5.0], [2, 2, 2]), &d);
        // Position 0: each sample is (1, 0) from the mean, squared distance 1; position 1: 0. Mean over positions 0.5.
        let s = token_spread(z).expect("two samples").into_scalar::<f32>();
        assert!((s - 0.5).abs() < 1e-6, "{s}");
        let one = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 2.0], [1, 1, 2]), &d);
        assert!(token_spread(one).is_none());
    }

    fn t3(v: Vec<f32>, shape: [usize; 3]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, shape), &cpu_device())
    }
    fn t2(v: Vec<f32>, shape: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v, shape), &cpu_device())
    }
    fn scalar(t: Tensor<1>) -> f32 {
        t.into_scalar::<f32>()
    }

    #[test]
    fn token_means_average_each_block_in_minus_one_to_one() {
        // A 4×2 image, blocks of 2: the left block black (−1), the right block white in one channel only.
        let (w, h) = (4, 2);
        let mut data = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 2..4 {
                data[y * w + x] = 255;
            }
        }
        let img = ChwImage { width: w, height: h, data };
        let m = teacher_token_means(&img, 2).expect("splits");
        assert_eq!(m.len(), 2);
        assert!((m[0] + 1.0).abs() < 1e-6, "{m:?}");
        // Channel 0 at +1, channels 1 and 2 at −1: mean −1/3.
        assert!((m[1] + 1.0 / 3.0).abs() < 1e-6, "{m:?}");
        assert!(teacher_token_means(&img, 3).is_err());
    }

    #[test]
    fn mask_weights_at_their_boundaries() {
        // p̄ = −1 (black) → 0; p̄ = 2τ − 1 → exactly 1; brighter stays 1; halfway (p̄ = τ − 1) → 0.5^γ.
        let (tau, gamma) = (0.2, 2.0);
        let w = mask_weights(&[-1.0, 2.0 * tau - 1.0, 1.0, tau - 1.0], tau, gamma);
        assert_eq!(w[0], 0.0);
        assert!((w[1] - 1.0).abs() < 1e-6);
        assert_eq!(w[2], 1.0);
        assert!((w[3] - 0.25).abs() < 1e-6, "{w:?}");
        // Below black (cannot happen after normalisation) clips to 0.
        assert_eq!(mask_weights(&[-3.0], tau, gamma)[0], 0.0);
    }

    #[test]
    fn masked_mse_matches_a_hand_computation() {
        // One sample, 2 tokens of width 2. ‖z_r − z_m‖²: token 0 → 1² + 2² = 5, token 1 → 3² + 0² = 9.
        let z_r = t3(vec![1.0, 2.0, 3.0, 0.0], [1, 2, 2]);
        let z_m = t3(vec![0.0, 0.0, 0.0, 0.0], [1, 2, 2]);
        // w = (1, 0.5): (5 + 4.5) / 1.5.
        let l = scalar(masked_mse(z_r.clone(), z_m.clone(), &[vec![1.0, 0.5]]).expect("shapes"));
        assert!((l - 9.5 / 1.5).abs() < 1e-5, "{l}");
        // Unmasked: (5 + 9) / 2.
        let l = scalar(masked_mse(z_r.clone(), z_m.clone(), &[vec![1.0, 1.0]]).expect("shapes"));
        assert!((l - 7.0).abs() < 1e-5, "{l}");
        // All weights zero: 0 (the ε keeps it finite).
        let l = scalar(masked_mse(z_r, z_m, &[vec![0.0, 0.0]]).expect("shapes"));
        assert_eq!(l, 0.0);
    }

    #[test]
    fn unit_tokens_compare_directions_whatever_the_scale() {
        // Token 0: (3, 4) → (0.6, 0.8); token 1 (0, 2) → (0, 1).
        let u = unit_tokens(t3(vec![3.0, 4.0, 0.0, 2.0], [1, 2, 2])).into_data().try_to_vec::<f32>().expect("f32");
        for (a, b) in u.iter().zip([0.6f32, 0.8, 0.0, 1.0]) {
            assert!((a - b).abs() < 1e-6, "{u:?}");
        }
        // ‖ẑ_r − ẑ_m‖² = 2 − 2cos: orthogonal tokens 2, opposite 4, mean 3; scaling the real tokens changes nothing,
        // which is what the raw MSE does not give (scaling by 0.1 cuts it 100-fold).
        let z_m = t3(vec![1.0, 0.0, 0.0, 1.0], [1, 2, 2]);
        for scale in [1.0f32, 0.1, 10.0] {
            let z_r = t3(vec![0.0, scale, 0.0, -scale], [1, 2, 2]);
            let l = scalar(masked_mse(unit_tokens(z_r), unit_tokens(z_m.clone()), &[vec![1.0, 1.0]]).expect("shapes"));
            assert!((l - 3.0).abs() < 1e-5, "scale {scale}: {l}");
        }
    }

    #[test]
    fn attention_kl_matches_a_hand_computation_and_vanishes_for_equal_maps() {
        let p = t2(vec![0.7, 0.2, 0.1], [1, 3]);
        let kl = scalar(attention_kl(p.clone(), p.clone(), 0.5));
        assert!(kl.abs() < 1e-6, "{kl}");
        // T_a = 1: p̃ = p (already normalised), KL(q ‖ p) = Σ q ln(q/p).
        let q = t2(vec![0.2, 0.3, 0.5], [1, 3]);
        let expect: f32 = [(0.2f32, 0.7f32), (0.3, 0.2), (0.5, 0.1)].iter().map(|(a, b)| a * (a / b).ln()).sum();
        let kl = scalar(attention_kl(p, q, 1.0));
        assert!((kl - expect).abs() < 1e-5, "{kl} against {expect}");
    }

    #[test]
    fn camera_attention_averages_heads_and_queries_then_normalises() {
        // [1 row, 2 heads, 1 query, 2 keys]: head means (0.2, 0.2) and (0.4, 0.0) → (0.3, 0.1) → (0.75, 0.25).
        let probs: Tensor<4> =
            Tensor::from_data(TensorData::new(vec![0.2f32, 0.2, 0.4, 0.0], [1, 2, 1, 2]), &cpu_device());
        let p = camera_attention(probs).into_data().try_to_vec::<f32>().expect("f32");
        assert!((p[0] - 0.75).abs() < 1e-6 && (p[1] - 0.25).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn no_gradient_reaches_the_teacher_side() {
        let device = cpu_device().autodiff();
        let z_r: Tensor<3> =
            Tensor::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 0.0], [1, 2, 2]), &device).require_grad();
        let z_m: Tensor<3> =
            Tensor::from_data(TensorData::new(vec![0.5f32, 0.0, 0.0, 1.0], [1, 2, 2]), &device).require_grad();
        let p_r: Tensor<2> = Tensor::from_data(TensorData::new(vec![0.6f32, 0.4], [1, 2]), &device).require_grad();
        let p_m: Tensor<2> = Tensor::from_data(TensorData::new(vec![0.3f32, 0.7], [1, 2]), &device).require_grad();
        let loss = masked_mse(z_r.clone(), z_m.clone(), &[vec![1.0, 1.0]]).expect("shapes")
            + attention_kl(p_r.clone(), p_m.clone(), 0.5);
        let grads = loss.backward();
        assert!(z_r.grad(&grads).is_some(), "the student embeddings get a gradient");
        assert!(p_r.grad(&grads).is_some(), "the student attention gets a gradient");
        assert!(z_m.grad(&grads).is_none(), "the teacher embeddings are detached");
        assert!(p_m.grad(&grads).is_none(), "the teacher attention is detached");
    }
}
