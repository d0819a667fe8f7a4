//! Stage 2 (paper §3.4, supplementary "Details of Reinforcement Fine-Tuning"): the reward of a sampled
//! candidate, group-relative advantages and the GRPO objective; [`crate::rft`] is the trainer that samples the
//! groups and steps the optimiser with them.
//!
//! - Reward (supplementary eqs. S2–S6): `r_i = r_driving(τ_i) + α_fmt·r_fmt(a_i)` with
//!   `r_driving = (NC + TTC + DAC)/3` from the NAVSIM v1 sub-scores of the decoded trajectory, and the format
//!   reward of the tokenizer crate. A candidate that breaks the action grammar gets `r_driving = 0` and trains
//!   through `r_fmt` alone. Each candidate is scored as navsim scores one plan (paired with the PDM-Closed
//!   reference of its scene's metric cache, never with its siblings: navsim normalises EP by the best proposal
//!   of a call). Every term is a switch: Table S1 (driving terms) and Table S2 (format terms).
//! - Advantages: `A_i = (r_i − mean_g)/(std_g + ε)` within the K candidates of one observation; a group whose
//!   rewards are all equal has zero advantage (reported as the share of such groups).
//! - Objective: `L = (1/N) Σ_i [−min(ρ_i A_i, clip(ρ_i, 1 − ε_c, 1 + ε_c) A_i) + β·D_i]` with the sequence-level
//!   ratio `ρ_i = π_θ(a_i|o)/π_old(a_i|o)` and the k3 estimator `D_i = q − log q − 1`, `q = π_ref(a_i|o)/π_θ(a_i|o)`
//!   (supplementary eq. for `D̂_KL,i`), log-likelihoods summed over the candidate's tokens. `π_old` and `π_ref`
//!   must be evaluated on the distribution the samples were drawn from (temperature, masking).

use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_pdm::{PreparedCache, V2Options};
use drivestack_tokenizer::reward::{format_reward, FormatReward, FormatRewardWeights, ALPHA_FMT};
use drivestack_tokenizer::vocab::action_tail;
use drivestack_tokenizer::{ActionTokenizer, TOKENS_PER_TRAJECTORY};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};
use crate::observe::plan_of;

/// The paper's clipping range ε_c.
pub const CLIP_RANGE: f64 = 0.18;
/// The paper's KL coefficient β.
pub const KL_BETA: f64 = 0.02;
/// The ε of the advantage's denominator.
pub const ADVANTAGE_EPS: f64 = 1e-4;
/// A group whose reward spread is below this has zero advantage (all candidates rewarded alike).
pub const ZERO_SPREAD: f64 = 1e-12;

/// Which driving terms make `r_driving` (Table S1's rows, plus whole-score options).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DrivingTerms {
    /// No driving reward (the format reward alone).
    None,
    /// NC.
    Nc,
    /// (NC + TTC)/2.
    NcTtc,
    /// (NC + TTC + DAC)/3, the paper's.
    #[default]
    NcTtcDac,
    /// PDMS (navsim v1).
    Pdms,
    /// EPDMS (navsim v2, human filter on, no EC: one frame).
    Epdms,
}

/// Which terms of eq. S3 make `r_fmt` (Table S2's rows), each with its paper weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FormatTerms {
    /// No format reward.
    None,
    /// λ_len·r_len.
    Len,
    /// λ_len·r_len + λ_range·r_range.
    LenRange,
    /// λ_len·r_len + λ_range·r_range + λ_schema·r_schema, the paper's.
    #[default]
    LenRangeSchema,
}

/// The stage-2 reward's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    pub driving: DrivingTerms,
    pub format: FormatTerms,
    /// α_fmt (0.20).
    pub alpha_fmt: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig { driving: DrivingTerms::default(), format: FormatTerms::default(), alpha_fmt: ALPHA_FMT }
    }
}

impl RewardConfig {
    /// The format reward with the configured terms (the switched-off terms weigh 0).
    pub fn format_value(&self, f: &FormatReward, w: &FormatRewardWeights) -> f64 {
        match self.format {
            FormatTerms::None => 0.0,
            FormatTerms::Len => w.lambda_len * f.r_len,
            FormatTerms::LenRange => w.lambda_len * f.r_len + w.lambda_range * f.r_range,
            FormatTerms::LenRangeSchema => {
                w.lambda_len * f.r_len + w.lambda_range * f.r_range + w.lambda_schema * f.r_schema
            }
        }
    }
}

/// The navsim sub-scores of a decodable candidate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrivingScores {
    /// NAVSIM v1 no at-fault collision (0, ½ or 1).
    pub nc: f64,
    /// NAVSIM v1 time to collision within bound.
    pub ttc: f64,
    /// NAVSIM v1 drivable area compliance.
    pub dac: f64,
    /// NAVSIM v1 ego progress (against the PDM-Closed reference of the scene's cache).
    pub ep: f64,
    /// NAVSIM v1 comfort.
    pub c: f64,
    /// NAVSIM v1 PDMS.
    pub pdms: f64,
    /// NAVSIM v2 EPDMS without EC (computed only when the driving reward needs it).
    pub epdms: Option<f64>,
}

/// The reward of one sampled candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateReward {
    /// Whether the tokens decode to a trajectory (the action grammar holds).
    pub valid: bool,
    /// The sub-scores of the decoded trajectory (`None` for an invalid candidate).
    pub scores: Option<DrivingScores>,
    /// r_driving (0 for an invalid candidate).
    pub driving: f64,
    /// The terms of eq. S3 as the tokenizer computes them.
    pub format_terms: FormatReward,
    /// r_fmt with the configured terms.
    pub format: f64,
    /// `r_driving + α_fmt·r_fmt`.
    pub total: f64,
}

/// The plan of a candidate's generated ids (up to and including the end token, or the whole sampled sequence
/// when it never ended) when they decode: the action grammar holds and the end token follows the 2S ids.
pub fn candidate_plan(tokenizer: &ActionTokenizer, generated: &[u32]) -> Option<Vec<[f64; 3]>> {
    let end = tokenizer.vocabulary().end_id;
    let tail = action_tail(generated, end);
    if tail.len() == generated.len() || tail.len() != TOKENS_PER_TRAJECTORY {
        return None;
    }
    plan_of(tokenizer, tail).ok()
}

/// The sub-scores of a decoded plan from one simulation: NAVSIM v1's, and EPDMS (v2, no EC) with `v2`.
/// Scoring errors (a cache without the agent futures v1 needs) are errors, not zero rewards.
pub fn driving_scores(cache: &PreparedCache, plan: &[[f64; 3]], v2: Option<V2Options>) -> Result<DrivingScores> {
    let scoring = |e: drivestack_pdm::PdmError| TrainError::Input(format!("scoring a candidate: {e}"));
    let states = cache.simulate(plan).map_err(scoring)?;
    let epdms = v2.map(|opts| cache.score_v2_states(states.clone(), opts).epdms);
    let v1 = cache.score_v1_states(states).map_err(scoring)?;
    Ok(DrivingScores { nc: v1.nc, ttc: v1.ttc, dac: v1.dac, ep: v1.ep, c: v1.c, pdms: v1.pdms, epdms })
}

/// The reward of a candidate whose generated ids are `generated` ([`candidate_plan`]), scored alone against its
/// scene's metric cache.
pub fn candidate_reward(
    cfg: &RewardConfig,
    tokenizer: &ActionTokenizer,
    cache: &PreparedCache,
    generated: &[u32],
) -> Result<CandidateReward> {
    let v2 = matches!(cfg.driving, DrivingTerms::Epdms).then(V2Options::default);
    let scores = match candidate_plan(tokenizer, generated) {
        Some(plan) => Some(driving_scores(cache, &plan, v2)?),
        None => None,
    };
    Ok(reward_of(cfg, tokenizer, generated, scores))
}

/// The reward of a candidate given its sub-scores (`None`: it does not decode).
pub fn reward_of(
    cfg: &RewardConfig,
    tokenizer: &ActionTokenizer,
    generated: &[u32],
    scores: Option<DrivingScores>,
) -> CandidateReward {
    let vocab = tokenizer.vocabulary();
    let w = FormatRewardWeights::default();
    let format_terms = format_reward(vocab, action_tail(generated, vocab.end_id), &w);
    let format = cfg.format_value(&format_terms, &w);
    let driving = scores.map_or(0.0, |s| driving_reward(cfg.driving, &s));
    CandidateReward {
        valid: scores.is_some(),
        scores,
        driving,
        format_terms,
        format,
        total: driving + cfg.alpha_fmt * format,
    }
}

/// The rewards of one observation's group, each candidate scored on its own (in parallel): a candidate's reward
/// does not depend on its siblings.
pub fn group_rewards(
    cfg: &RewardConfig,
    tokenizer: &ActionTokenizer,
    cache: &PreparedCache,
    candidates: &[Vec<u32>],
) -> Result<Vec<CandidateReward>> {
    use rayon::prelude::*;
    candidates.par_iter().map(|c| candidate_reward(cfg, tokenizer, cache, c)).collect()
}

/// r_driving of a decodable candidate's sub-scores.
pub fn driving_reward(terms: DrivingTerms, s: &DrivingScores) -> f64 {
    match terms {
        DrivingTerms::None => 0.0,
        DrivingTerms::Nc => s.nc,
        DrivingTerms::NcTtc => (s.nc + s.ttc) / 2.0,
        DrivingTerms::NcTtcDac => (s.nc + s.ttc + s.dac) / 3.0,
        DrivingTerms::Pdms => s.pdms,
        DrivingTerms::Epdms => s.epdms.unwrap_or(0.0),
    }
}

/// Group-relative advantages `(r_i − mean)/(std + ε)` (population std); all zero when the rewards are equal
/// (spread below [`ZERO_SPREAD`]) or the group has fewer than two candidates. Never NaN for finite rewards.
pub fn group_advantages(rewards: &[f64], eps: f64) -> Vec<f64> {
    let n = rewards.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mean = rewards.iter().sum::<f64>() / n as f64;
    let var = rewards.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n as f64;
    let spread = rewards.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - rewards.iter().cloned().fold(f64::INFINITY, f64::min);
    if spread < ZERO_SPREAD {
        return vec![0.0; n];
    }
    let std = var.sqrt();
    rewards.iter().map(|r| (r - mean) / (std + eps)).collect()
}

/// The k3 estimate of KL(π_θ ‖ π_ref) from one sample: `q − log q − 1` with `log q = log π_ref − log π_θ`.
pub fn k3_kl(logp_theta: f64, logp_ref: f64) -> f64 {
    let log_q = logp_ref - logp_theta;
    log_q.exp() - log_q - 1.0
}

/// The GRPO objective of N candidates and what it saw.
pub struct GrpoLoss {
    /// The scalar loss (differentiable through the current log-probabilities).
    pub loss: Tensor<1>,
    /// Mean clipped surrogate `min(ρA, clip(ρ)A)`.
    pub surrogate: f64,
    /// Mean k3 KL to the reference.
    pub kl: f64,
    /// Share of candidates whose ratio lies outside `[1 − ε_c, 1 + ε_c]`.
    pub clip_fraction: f64,
}

/// The GRPO loss of candidates with current sequence log-probabilities `logp` (`[N]`, the graph the gradient
/// flows through), their log-probabilities under the sampling policy (`old`) and the frozen reference
/// (`reference`), and their advantages.
pub fn grpo_loss(
    logp: Tensor<1>,
    old: &[f64],
    reference: &[f64],
    advantages: &[f64],
    clip_range: f64,
    beta: f64,
) -> Result<GrpoLoss> {
    let n = logp.dims()[0];
    if old.len() != n || reference.len() != n || advantages.len() != n || n == 0 {
        return Err(TrainError::Input(format!(
            "GRPO loss: {n} log-probabilities, {} old, {} reference, {} advantages (must be equal and > 0)",
            old.len(),
            reference.len(),
            advantages.len()
        )));
    }
    let device = logp.device();
    let vec = |v: &[f64]| -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.iter().map(|&x| x as f32).collect::<Vec<f32>>(), [n]), &device)
    };
    let (old_t, ref_t, adv_t) = (vec(old), vec(reference), vec(advantages));
    let ratio = (logp.clone() - old_t).exp();
    let unclipped = ratio.clone() * adv_t.clone();
    let clipped = ratio.clone().clamp(1.0 - clip_range, 1.0 + clip_range) * adv_t;
    let surrogate = unclipped.min_pair(clipped);
    let log_q = ref_t - logp;
    let kl = log_q.clone().exp() - log_q - 1.0;
    let loss = (kl.clone() * beta - surrogate.clone()).mean();
    let host = |t: Tensor<1>| -> Vec<f32> { t.into_data().try_to_vec::<f32>().unwrap_or_default() };
    let ratios = host(ratio.detach());
    let clip_fraction =
        ratios.iter().filter(|r| (**r as f64) < 1.0 - clip_range || (**r as f64) > 1.0 + clip_range).count() as f64
            / n as f64;
    let mean = |v: Vec<f32>| v.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
    Ok(GrpoLoss { loss, surrogate: mean(host(surrogate.detach())), kl: mean(host(kl.detach())), clip_fraction })
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_model::cpu_device;

    #[test]
    fn advantages_normalise_within_the_group() {
        // Rewards 1, 2, 3: mean 2, population std sqrt(2/3).
        let a = group_advantages(&[1.0, 2.0, 3.0], ADVANTAGE_EPS);
        let std = (2.0f64 / 3.0).sqrt();
        for (got, want) in a.iter().zip([-1.0 / (std + 1e-4), 0.0, 1.0 / (std + 1e-4)]) {
            assert!((got - want).abs() < 1e-12, "{a:?}");
        }
        // The advantage of a candidate moves with its siblings (it is relative), its sign with its rank.
        let b = group_advantages(&[1.0, 2.0, 30.0], ADVANTAGE_EPS);
        assert!(b[0] < 0.0 && b[1] < 0.0 && b[2] > 0.0, "{b:?}");
    }

    #[test]
    fn equal_rewards_give_zero_advantage_and_no_nan() {
        // 0.1 three times does not sum to exactly 0.3: the spread rule, not the float mean, decides.
        for g in [vec![0.1, 0.1, 0.1], vec![1.0 / 3.0; 3], vec![0.0; 3], vec![0.7]] {
            let a = group_advantages(&g, ADVANTAGE_EPS);
            assert!(a.iter().all(|x| *x == 0.0), "{g:?} -> {a:?}");
        }
        assert!(group_advantages(&[], ADVANTAGE_EPS).is_empty());
        // A tiny but real spread is amplified only up to 1/ε, never to infinity.
        let a = group_advantages(&[0.0, 0.0, 1e-9], ADVANTAGE_EPS);
        assert!(a.iter().all(|x| x.is_finite() && x.abs() < 1.0), "{a:?}");
    }

    #[test]
    fn k3_is_zero_for_equal_policies_and_matches_its_formula() {
        assert_eq!(k3_kl(-3.2, -3.2), 0.0);
        // log q = −0.5: q − log q − 1 = e^−0.5 + 0.5 − 1.
        let want = (-0.5f64).exp() + 0.5 - 1.0;
        assert!((k3_kl(-1.0, -1.5) - want).abs() < 1e-15);
        assert!(k3_kl(-1.0, -1.5) > 0.0 && k3_kl(-1.5, -1.0) > 0.0);
    }

    fn loss_of(logp: &[f32], old: &[f64], reference: &[f64], adv: &[f64], beta: f64) -> (GrpoLoss, Vec<f32>) {
        let device = cpu_device().autodiff();
        let x: Tensor<1> = Tensor::from_data(TensorData::new(logp.to_vec(), [logp.len()]), &device).require_grad();
        let l = grpo_loss(x.clone(), old, reference, adv, CLIP_RANGE, beta).expect("sizes agree");
        let grads = l.loss.clone().backward();
        let g = x.grad(&grads).expect("the log-probabilities get a gradient").into_data().try_to_vec::<f32>().unwrap();
        (l, g)
    }

    #[test]
    fn clipped_surrogate_on_a_hand_computed_group() {
        // Three candidates, the reference equal to the current policy (KL 0):
        // ρ = e^0.1 ≈ 1.105 (inside the clip range), A = +1: surrogate ρ·A;
        // ρ = e^0.5 ≈ 1.649 (above 1.18), A = +1: clipped to 1.18, no gradient;
        // ρ = e^0.5, A = −1: min(−1.649, −1.18) = −1.649, unclipped (the pessimistic side keeps the gradient).
        let logp = [0.1f32, 0.5, 0.5];
        let (l, g) = loss_of(&logp, &[0.0; 3], &[0.1, 0.5, 0.5], &[1.0, 1.0, -1.0], KL_BETA);
        let (r1, r2) = (0.1f64.exp(), 0.5f64.exp());
        let surr = [r1, 1.18, -r2];
        let want = -(surr.iter().sum::<f64>()) / 3.0;
        let got = l.loss.into_scalar::<f32>() as f64;
        assert!((got - want).abs() < 1e-5, "loss {got} vs {want}");
        assert!((l.surrogate - surr.iter().sum::<f64>() / 3.0).abs() < 1e-5);
        assert!(l.kl.abs() < 1e-7, "{}", l.kl);
        assert!((l.clip_fraction - 2.0 / 3.0).abs() < 1e-12);
        // d/dlogp of −ρA/3 is −ρA/3; the clipped candidate has none. The KL's gradient is 0 at q = 1.
        let want_g = [-r1 / 3.0, 0.0, r2 / 3.0];
        for (a, b) in g.iter().zip(want_g) {
            assert!((*a as f64 - b).abs() < 1e-5, "{g:?} vs {want_g:?}");
        }
    }

    #[test]
    fn the_kl_term_pulls_towards_the_reference() {
        // Zero advantages: the loss is β·mean(k3); its gradient in log π_θ is β·(1 − q)/N, which lowers log π_θ
        // where the reference gives less probability (q < 1).
        let (l, g) = loss_of(&[-1.0, -2.0], &[-1.0, -2.0], &[-1.5, -2.0], &[0.0, 0.0], 0.5);
        let k = k3_kl(-1.0, -1.5);
        assert!((l.kl - k / 2.0).abs() < 1e-6, "{} vs {}", l.kl, k / 2.0);
        assert!((l.loss.into_scalar::<f32>() as f64 - 0.5 * k / 2.0).abs() < 1e-6);
        let q = (-0.5f64).exp();
        assert!((g[0] as f64 - 0.5 * (1.0 - q) / 2.0).abs() < 1e-6, "{g:?}");
        assert!(g[1].abs() < 1e-7, "{g:?}");
    }

    #[test]
    fn mismatched_sizes_are_an_error() {
        let device = cpu_device();
        let x: Tensor<1> = Tensor::from_data(TensorData::new(vec![0.0f32; 2], [2]), &device);
        assert!(grpo_loss(x, &[0.0], &[0.0, 0.0], &[0.0, 0.0], CLIP_RANGE, KL_BETA).is_err());
    }

    /// A scene of a small world with its metric cache, and a 4 × 8 codebook fitted on the world's experts.
    fn scored_scene() -> (PreparedCache, ActionTokenizer, drivestack_scene::Scene) {
        use drivestack_world::{generate_world, WorldConfig};
        let cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
        let w = generate_world(&cfg, 5, 2, |_| ()).expect("the small world simulates");
        let map = drivestack_scene::Map::new(w.maps[0].clone());
        let scenes: Vec<_> = w.logs.iter().flat_map(|l| l.scenes.iter().cloned()).collect();
        let experts: Vec<_> = scenes.iter().map(|s| s.future_trajectory()).filter(|t| t.poses.len() == 8).collect();
        let fit_cfg = drivestack_tokenizer::FitConfig { scales: 4, codes: 8, ..Default::default() };
        let (codebook, _) = drivestack_tokenizer::fit(&experts, &fit_cfg).expect("fits");
        let tokenizer = ActionTokenizer::new(codebook, 1000, 5).expect("a tokenizer");
        // A moving scene, so that the plan has something to collide with or leave the road by.
        let scene = scenes.iter().find(|s| s.current_frame().ego.velocity.x > 2.0).expect("a moving scene").clone();
        let cache = drivestack_pdm::MetricCache::from_scene(&scene, &map).expect("a metric cache");
        (PreparedCache::new(&cache).expect("prepares"), tokenizer, scene)
    }

    #[test]
    fn rewards_of_valid_and_invalid_candidates() {
        let (cache, tok, scene) = scored_scene();
        let end = tok.vocabulary().end_id;
        let mut expert = tok.encode(&scene.future_trajectory()).expect("encodes").to_vec();
        expert.push(end);
        let cfg = RewardConfig::default();
        let r = candidate_reward(&cfg, &tok, &cache, &expert).expect("scores");
        assert!(r.valid);
        // The driving reward is the mean of the v1 sub-scores of the decoded plan, scored alone.
        let plan: Vec<[f64; 3]> =
            tok.decode(&expert[..8]).expect("decodes").poses.iter().map(|p| [p.x, p.y, p.heading]).collect();
        let v1 = cache.score_v1(&plan).expect("v1");
        assert!((r.driving - (v1.nc + v1.ttc + v1.dac) / 3.0).abs() < 1e-12, "{r:?}");
        // A well-formed tail has r_fmt = 1.
        assert!((r.format - 1.0).abs() < 1e-12 && (r.total - (r.driving + 0.2)).abs() < 1e-12, "{r:?}");

        // Scale and code swapped in the first segment: ungrammatical, driving reward 0, format reward only.
        let mut swapped = expert.clone();
        swapped.swap(0, 1);
        let bad = candidate_reward(&cfg, &tok, &cache, &swapped).expect("scores");
        assert!(!bad.valid && bad.scores.is_none() && bad.driving == 0.0, "{bad:?}");
        assert!((bad.format - (0.05 + 0.35 + 0.60 * 6.0 / 8.0)).abs() < 1e-12, "{bad:?}");
        assert!((bad.total - 0.2 * bad.format).abs() < 1e-12);
        // Never ended (no end token): not decodable either, even with 8 well-formed action tokens.
        let open = candidate_reward(&cfg, &tok, &cache, &expert[..8]).expect("scores");
        assert!(!open.valid && open.driving == 0.0, "{open:?}");

        // A candidate's reward does not change with its siblings.
        let a = group_rewards(&cfg, &tok, &cache, &[expert.clone(), swapped.clone()]).expect("scores");
        let b =
            group_rewards(&cfg, &tok, &cache, &[expert.clone(), expert.clone(), expert[..8].to_vec()]).expect("scores");
        assert_eq!(a[0], b[0]);
        assert_eq!(a[0], r);

        // The whole-score options: PDMS and EPDMS of the plan.
        let pd = candidate_reward(&RewardConfig { driving: DrivingTerms::Pdms, ..cfg }, &tok, &cache, &expert).unwrap();
        assert!((pd.driving - v1.pdms).abs() < 1e-12);
        let ep =
            candidate_reward(&RewardConfig { driving: DrivingTerms::Epdms, ..cfg }, &tok, &cache, &expert).unwrap();
        let v2 = cache.score_v2(&plan, V2Options::default()).expect("v2");
        assert!((ep.driving - v2.epdms).abs() < 1e-12);
    }

    #[test]
    fn format_terms_switch_exactly_their_weights() {
        let f = FormatReward { r_len: 0.5, r_range: 0.25, r_schema: 0.75, r_fmt: 0.0 };
        let w = FormatRewardWeights::default();
        let at = |format| RewardConfig { format, ..RewardConfig::default() }.format_value(&f, &w);
        assert_eq!(at(FormatTerms::None), 0.0);
        assert!((at(FormatTerms::Len) - 0.05 * 0.5).abs() < 1e-15);
        assert!((at(FormatTerms::LenRange) - (0.05 * 0.5 + 0.35 * 0.25)).abs() < 1e-15);
        assert!((at(FormatTerms::LenRangeSchema) - (0.05 * 0.5 + 0.35 * 0.25 + 0.60 * 0.75)).abs() < 1e-15);
    }

    #[test]
    fn driving_terms_average_the_named_sub_scores() {
        let s = DrivingScores { nc: 0.5, ttc: 0.0, dac: 1.0, ep: 0.7, c: 1.0, pdms: 0.3, epdms: None };
        assert_eq!(driving_reward(DrivingTerms::None, &s), 0.0);
        assert_eq!(driving_reward(DrivingTerms::Nc, &s), 0.5);
        assert_eq!(driving_reward(DrivingTerms::NcTtc, &s), 0.25);
        assert!((driving_reward(DrivingTerms::NcTtcDac, &s) - 0.5).abs() < 1e-15);
        assert_eq!(driving_reward(DrivingTerms::Pdms, &s), 0.3);
    }
}
