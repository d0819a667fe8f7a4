//! The self-critic's heads (paper §3.5, Fig. 2): a score head that ranks the actor's sampled candidates and a
//! refinement head that corrects one within bounds, both reading the actor's environment tokens.
//!
//! * Environment tokens `E = H[K_env]`: the last-layer (final-norm) hidden states of the actor's prefix at the
//!   camera and BEV positions ([`environment_tokens`]), computed once by the prefill that also serves decoding.
//! * `E_h = P_h(E)` (a linear map to the heads' width `d_h`, then LayerNorm) and its mean `e_h`.
//! * Score head `S(τ, e_h) → ŝ ∈ [0, 1]`: an MLP over `[embed(τ) ‖ e_h]` with a sigmoid; trained with
//!   [`loss::score_loss`] (SmoothL1 + gap-weighted rank term).
//! * Refinement head `τ_ref = τ_0 + Δ_max ⊙ tanh(R(τ_0, E_h))`: one token per pose, self-attention over the
//!   poses and cross-attention to `E_h` ([`attention::RefineBlock`]); the output layer starts at zero, so an
//!   untrained head returns `τ_0`; trained second-best → best with [`loss::refine_loss`].
//! * [`gate::choose`]: the inference gate (take the best candidate when its score reaches δ_s, else refine it).
//! * [`checkpoint`]: a versioned, atomically written critic directory.
//!
//! The actor stays frozen while the heads train; they hold no reference to it.

pub mod attention;
pub mod bench;
pub mod checkpoint;
pub mod gate;
pub mod loss;

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::actor::init::Init;
use crate::error::{ModelError, Result};
use crate::layers::{Dense, LayerNorm};
use attention::RefineBlock;

/// Values per pose: x, y (metres, ego frame) and heading (radians).
pub const POSE_DIMS: usize = 3;

/// The critic's sizes and bounds. The paper fixes Δ_max; it leaves the widths open (chosen here for the
/// from-scratch presets: the heads are a small fraction of the actor's cost, Fig. S1's +2 ms / +6 ms).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticConfig {
    /// Width of the actor's hidden states `D` (the input of `P_h`).
    pub d_model: usize,
    /// The heads' width `d_h`.
    pub d_h: usize,
    /// Poses per trajectory (8 for NAVSIM's 4 s at 2 Hz).
    pub poses: usize,
    /// Hidden width of the score MLP.
    pub score_hidden: usize,
    /// Attention blocks of the refinement head.
    pub refine_layers: usize,
    /// Attention heads per block (divides `d_h`).
    pub refine_heads: usize,
    /// Δ_max per pose: the largest correction of x and y (m) and heading (rad); the paper's (3, 3, 0.3).
    pub delta_max: [f64; POSE_DIMS],
    /// Positions enter the heads divided by this (m), so that their inputs are of order one.
    pub position_scale: f64,
}

impl CriticConfig {
    /// The defaults for an actor whose decoder is `d_model` wide.
    pub fn for_actor(d_model: usize) -> CriticConfig {
        CriticConfig {
            d_model,
            d_h: 128,
            poses: 8,
            score_hidden: 256,
            refine_layers: 2,
            refine_heads: 4,
            delta_max: [3.0, 3.0, 0.3],
            position_scale: 10.0,
        }
    }

    /// Checks the sizes; the error names the setting and what was expected.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &str, message: String| Err(ModelError::invalid_config(field, format!("critic.{field}: {message}")));
        for (field, v) in
            [("d_model", self.d_model), ("d_h", self.d_h), ("poses", self.poses), ("score_hidden", self.score_hidden)]
        {
            if v == 0 {
                return bad(field, "expected at least 1".into());
            }
        }
        if self.refine_heads == 0 || !self.d_h.is_multiple_of(self.refine_heads) {
            return bad("refine_heads", format!("{} must divide d_h ({})", self.refine_heads, self.d_h));
        }
        if !self.delta_max.iter().all(|d| d.is_finite() && *d >= 0.0) {
            return bad("delta_max", format!("{:?}: expected finite values >= 0", self.delta_max));
        }
        if !(self.position_scale.is_finite() && self.position_scale > 0.0) {
            return bad("position_scale", format!("{}: expected a finite value > 0", self.position_scale));
        }
        Ok(())
    }
}

/// Gathers the environment tokens `E = H[K_env]` `[B, N, D]` from final-norm hidden states `[B, L, D]` at the
/// prompt's environment positions (camera, then BEV; one layout per batch).
pub fn environment_tokens(hidden: Tensor<3>, env_positions: &[usize]) -> Result<Tensor<3>> {
    let [_, l, _] = hidden.dims();
    if env_positions.is_empty() {
        return Err(ModelError::Input("critic: the prompt has no environment tokens (camera or BEV)".into()));
    }
    if let Some(&p) = env_positions.iter().find(|&&p| p >= l) {
        return Err(ModelError::Input(format!("critic: environment position {p} outside a prefix of {l}")));
    }
    let ids: Vec<i64> = env_positions.iter().map(|&p| p as i64).collect();
    let n = ids.len();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(ids, [n]), &hidden.device());
    Ok(hidden.select(1, idx))
}

/// The critic: `P_h`, the score head and the refinement head.
#[derive(Module, Debug)]
pub struct Critic {
    /// `P_h`: D → d_h.
    pub env_proj: Dense,
    /// LayerNorm after `P_h`.
    pub env_norm: LayerNorm,
    /// Trajectory embedding of the score head: poses × 3 → d_h.
    pub score_traj: Dense,
    /// Score MLP, `[embed(τ) ‖ e_h]` → hidden.
    pub score_fc1: Dense,
    /// Score MLP, hidden → 1 (then the sigmoid).
    pub score_fc2: Dense,
    /// Pose embedding of the refinement head: 3 → d_h.
    pub refine_in: Dense,
    /// Learned embedding of the pose index `[poses, d_h]`.
    pub refine_pos: Param<Tensor<2>>,
    /// Self- and cross-attention blocks.
    pub refine_blocks: Vec<RefineBlock>,
    /// Final LayerNorm of the refinement head.
    pub refine_norm: LayerNorm,
    /// d_h → 3, zero at initialisation (an untrained head leaves τ_0 unchanged).
    pub refine_out: Dense,
    /// The configuration.
    #[module(skip)]
    pub config: CriticConfig,
}

impl Critic {
    /// A fresh critic with seeded weights.
    pub fn new(config: CriticConfig, seed: u64, device: &Device) -> Result<Critic> {
        config.validate()?;
        let mut init = Init::new(seed, device);
        let (d, dh) = (config.d_model, config.d_h);
        let traj = config.poses * POSE_DIMS;
        let env_proj = init.dense(d, dh, true);
        let env_norm = init.layer_norm(dh, 1e-5);
        let score_traj = init.dense(traj, dh, true);
        let score_fc1 = init.dense(2 * dh, config.score_hidden, true);
        let score_fc2 = init.dense(config.score_hidden, 1, true);
        let refine_in = init.dense(POSE_DIMS, dh, true);
        let refine_pos = init.param([config.poses, dh], 0.02);
        let refine_blocks =
            (0..config.refine_layers).map(|_| RefineBlock::new(&mut init, dh, config.refine_heads)).collect();
        let refine_norm = init.layer_norm(dh, 1e-5);
        let refine_out =
            Dense { weight: init.constant([dh, POSE_DIMS], 0.0), bias: Some(init.constant([POSE_DIMS], 0.0)) };
        Ok(Critic {
            env_proj,
            env_norm,
            score_traj,
            score_fc1,
            score_fc2,
            refine_in,
            refine_pos,
            refine_blocks,
            refine_norm,
            refine_out,
            config,
        })
    }

    /// `E_h = LN(P_h(E))` `[B, N, d_h]` from environment tokens `[B, N, D]`.
    pub fn project(&self, env: Tensor<3>) -> Tensor<3> {
        self.env_norm.forward(self.env_proj.forward(env))
    }

    /// The pooled `e_h` `[B, d_h]` (the mean over the environment tokens).
    pub fn pool(&self, env_h: Tensor<3>) -> Tensor<2> {
        env_h.mean_dim(1).squeeze_dim(1)
    }

    /// Trajectories `[..., poses, 3]` in the heads' input units (positions divided by `position_scale`).
    fn normalise<const D: usize>(&self, traj: Tensor<D>) -> Tensor<D> {
        let s = 1.0 / self.config.position_scale as f32;
        let scale = Tensor::<1>::from_data(TensorData::new(vec![s, s, 1.0], [POSE_DIMS]), &traj.device());
        traj * scale.unsqueeze()
    }

    /// Scores ŝ ∈ [0, 1] `[B, K]` of K candidates per observation: `trajs` `[B, K, poses, 3]`, `pooled` `[B, d_h]`.
    pub fn score(&self, trajs: Tensor<4>, pooled: Tensor<2>) -> Tensor<2> {
        let [b, k, t, c] = trajs.dims();
        let x = self.normalise(trajs).reshape([b, k, t * c]);
        let embed = activation::gelu(self.score_traj.forward(x));
        let dh = self.config.d_h;
        let ctx = pooled.unsqueeze_dim::<3>(1).expand([b, k, dh]);
        let h = activation::gelu(self.score_fc1.forward(Tensor::cat(vec![embed, ctx], 2)));
        activation::sigmoid(self.score_fc2.forward(h)).reshape([b, k])
    }

    /// The bounded residual `Δ_max ⊙ tanh(R(τ_0, E_h))` `[B, poses, 3]` for `tau0` `[B, poses, 3]`.
    pub fn residual(&self, tau0: Tensor<3>, env_h: Tensor<3>) -> Tensor<3> {
        let device = tau0.device();
        let mut x = self.refine_in.forward(self.normalise(tau0)) + self.refine_pos.val().unsqueeze();
        for block in &self.refine_blocks {
            x = block.forward(x, env_h.clone());
        }
        let raw = self.refine_out.forward(self.refine_norm.forward(x));
        let dm: Vec<f32> = self.config.delta_max.iter().map(|&d| d as f32).collect();
        let dmax = Tensor::<1>::from_data(TensorData::new(dm, [POSE_DIMS]), &device);
        raw.tanh() * dmax.unsqueeze()
    }

    /// `τ_ref = τ_0 + Δ_max ⊙ tanh(R(τ_0, E_h))` `[B, poses, 3]`.
    pub fn refine(&self, tau0: Tensor<3>, env_h: Tensor<3>) -> Tensor<3> {
        tau0.clone() + self.residual(tau0, env_h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::HostTensor;

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        HostTensor::from_tensor(t).data
    }

    fn small() -> CriticConfig {
        CriticConfig { d_model: 24, d_h: 16, score_hidden: 32, refine_heads: 4, ..CriticConfig::for_actor(24) }
    }

    #[test]
    fn the_environment_tokens_are_the_hidden_rows_at_the_environment_positions() {
        let device = crate::cpu_device();
        let data: Vec<f32> = (0..2 * 5 * 3).map(|v| v as f32).collect();
        let hidden = Tensor::<3>::from_data(TensorData::new(data, [2, 5, 3]), &device);
        let e = environment_tokens(hidden.clone(), &[1, 3]).expect("gathers");
        assert_eq!(e.dims(), [2, 2, 3]);
        assert_eq!(host(e), vec![3., 4., 5., 9., 10., 11., 18., 19., 20., 24., 25., 26.]);
        assert!(environment_tokens(hidden.clone(), &[]).is_err());
        let err = environment_tokens(hidden, &[5]).expect_err("outside the prefix").to_string();
        assert!(err.contains("position 5"), "{err}");
    }

    #[test]
    fn scores_lie_in_the_unit_interval_and_an_untrained_refinement_returns_its_input() {
        let device = crate::cpu_device();
        let critic = Critic::new(small(), 3, &device).expect("builds");
        let mut init = Init::new(9, &device);
        let env_h = critic.project(init.gaussian([2, 6, 24], 1.0));
        let trajs = init.gaussian([2, 4, 8, 3], 20.0);
        let s = host(critic.score(trajs.clone(), critic.pool(env_h.clone())));
        assert_eq!(s.len(), 8);
        assert!(s.iter().all(|v| (0.0..=1.0).contains(v)), "{s:?}");
        // Different candidates get different scores (the head reads the trajectory).
        assert!(s.windows(2).any(|w| (w[0] - w[1]).abs() > 1e-6), "{s:?}");
        let tau0 = trajs.narrow(1, 0, 1).squeeze_dim::<3>(1);
        let out = host(critic.refine(tau0.clone(), env_h));
        assert_eq!(out, host(tau0));
    }

    #[test]
    fn the_refinement_never_moves_a_pose_further_than_delta_max() {
        let device = crate::cpu_device();
        let mut critic = Critic::new(small(), 4, &device).expect("builds");
        let mut init = Init::new(11, &device);
        // A trained-looking, large output layer so that tanh saturates on some entries.
        critic.refine_out = init.dense_scaled(16, 3, true, 50.0);
        let dmax = critic.config.delta_max;
        let mut saturated = 0;
        for scale in [0.1f32, 1.0, 30.0, 1e4] {
            let env_h = critic.project(init.gaussian([3, 5, 24], scale));
            let tau0 = init.gaussian([3, 8, 3], scale);
            let delta = host(critic.residual(tau0.clone(), env_h.clone()));
            for (i, d) in delta.iter().enumerate() {
                let bound = dmax[i % 3] as f32;
                assert!(d.abs() <= bound, "|Δ| {d} > {bound} at {i} (input scale {scale})");
                saturated += usize::from(d.abs() > 0.99 * bound);
            }
            // τ_ref is τ_0 plus that residual (up to the rounding of the sum).
            let (refined, tau) = (host(critic.refine(tau0.clone(), env_h)), host(tau0));
            for ((r, t), d) in refined.iter().zip(&tau).zip(&delta) {
                assert!((r - (t + d)).abs() <= 1e-6 * (t.abs() + 1.0), "{r} vs {t} + {d}");
            }
        }
        assert!(saturated > 0, "the test never reached the bound");
    }

    #[test]
    fn bad_sizes_are_refused_by_name() {
        let mut c = small();
        c.refine_heads = 3;
        assert!(c.validate().unwrap_err().to_string().contains("refine_heads"));
        let mut c = small();
        c.delta_max = [3.0, -1.0, 0.3];
        assert!(c.validate().unwrap_err().to_string().contains("delta_max"));
        assert!(Critic::new(c, 1, &crate::cpu_device()).is_err());
    }
}
