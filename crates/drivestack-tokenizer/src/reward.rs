//! The stage-2 format reward (supplementary eqs. S3–S6):
//!
//! r_fmt = λ_len r_len + λ_range r_range + λ_schema r_schema, with, for an action tail **a** of length L,
//! - r_len = 1 − |L − 2S| / 2S (S4),
//! - r_range = 1 − (1 / max(L, 1)) Σ_j 1[a_j ∉ V_act] (S5),
//! - r_schema = 1 − (1 / 2S) Σ_s (1[a_{2s−1} ∉ V_scale] + 1[a_{2s} ∉ V_traj]) (S6), where a slot past the end of
//!   an early-terminated tail is a violation.
//!
//! Taken literally as the paper writes them: r_len is not clamped and becomes negative for L > 4S (the grammar
//! mask makes such tails impossible under constrained decoding); r_schema looks at the first 2S slots only;
//! the empty tail scores r_len = 0, r_range = 1, r_schema = 0.

use crate::segment::TOKENS_PER_TRAJECTORY;
use crate::vocab::{TokenKind, Vocabulary};
use serde::{Deserialize, Serialize};

/// Weight of the format reward in the stage-2 reward (supplementary S2, α_fmt = 0.20); the trainer combines it.
pub const ALPHA_FMT: f64 = 0.20;

/// The λ weights of eq. S3 (supplementary S2: λ_len = 0.05, λ_range = 0.35, λ_schema = 0.60).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FormatRewardWeights {
    pub lambda_len: f64,
    pub lambda_range: f64,
    pub lambda_schema: f64,
}

impl Default for FormatRewardWeights {
    fn default() -> Self {
        Self { lambda_len: 0.05, lambda_range: 0.35, lambda_schema: 0.60 }
    }
}

/// The three terms and their weighted sum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FormatReward {
    pub r_len: f64,
    pub r_range: f64,
    pub r_schema: f64,
    pub r_fmt: f64,
}

/// r_len (eq. S4).
pub fn r_len(tail_len: usize) -> f64 {
    let target = TOKENS_PER_TRAJECTORY as f64;
    1.0 - (tail_len as f64 - target).abs() / target
}

/// r_range (eq. S5).
pub fn r_range(vocab: &Vocabulary, tail: &[u32]) -> f64 {
    let outside = tail.iter().filter(|&&id| !vocab.action_ids().contains(&id)).count();
    1.0 - outside as f64 / tail.len().max(1) as f64
}

/// r_schema (eq. S6): odd slots (1-based) must be scale tokens, even slots code tokens; missing slots count.
pub fn r_schema(vocab: &Vocabulary, tail: &[u32]) -> f64 {
    let violations = (0..TOKENS_PER_TRAJECTORY)
        .filter(|&j| {
            let kind = tail.get(j).map(|&id| vocab.kind(id));
            !matches!((j % 2, kind), (0, Some(TokenKind::Scale(_))) | (1, Some(TokenKind::Code(_))))
        })
        .count();
    1.0 - violations as f64 / TOKENS_PER_TRAJECTORY as f64
}

/// The format reward of an action tail (the generated ids before the end token, see
/// [`crate::vocab::action_tail`]).
pub fn format_reward(vocab: &Vocabulary, tail: &[u32], w: &FormatRewardWeights) -> FormatReward {
    let (l, r, s) = (r_len(tail.len()), r_range(vocab, tail), r_schema(vocab, tail));
    FormatReward {
        r_len: l,
        r_range: r,
        r_schema: s,
        r_fmt: w.lambda_len * l + w.lambda_range * r + w.lambda_schema * s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const V: Vocabulary = Vocabulary { base: 100, end_id: 7, scales: 4, codes: 10 };
    const S: u32 = 100; // a scale id
    const C: u32 = 104; // a code id

    fn reward(tail: &[u32]) -> FormatReward {
        format_reward(&V, tail, &FormatRewardWeights::default())
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn a_valid_tail_scores_one() {
        let r = reward(&[S, C, S + 1, C + 1, S + 2, C + 2, S + 3, C + 9]);
        assert_eq!((r.r_len, r.r_range, r.r_schema), (1.0, 1.0, 1.0));
        assert!(close(r.r_fmt, 1.0));
    }

    #[test]
    fn early_termination_counts_missing_slots() {
        // L = 5: r_len = 1 − 3/8, all in V_act, 3 of 8 slots missing.
        let r = reward(&[S, C, S, C, S]);
        assert!(close(r.r_len, 0.625) && close(r.r_range, 1.0) && close(r.r_schema, 0.625));
        assert!(close(r.r_fmt, 0.05 * 0.625 + 0.35 + 0.60 * 0.625));
        assert!(close(r.r_fmt, 0.75625));
        // The empty tail: r_len 0, r_range 1 − 0/1, r_schema 0.
        let r = reward(&[]);
        assert_eq!((r.r_len, r.r_range, r.r_schema), (0.0, 1.0, 0.0));
        assert!(close(r.r_fmt, 0.35));
    }

    #[test]
    fn out_of_vocabulary_ids_cost_range_and_schema() {
        // A text id (42) and the id past the vocabulary (114) in slots 2 and 7.
        let r = reward(&[S, 42, S, C, S, C, 114, C]);
        assert!(close(r.r_len, 1.0));
        assert!(close(r.r_range, 0.75));
        assert!(close(r.r_schema, 0.75));
        assert!(close(r.r_fmt, 0.05 + 0.35 * 0.75 + 0.60 * 0.75));
        // The end id itself is not an action token.
        assert!(close(reward(&[S, C, 7]).r_range, 1.0 - 1.0 / 3.0));
    }

    #[test]
    fn swapped_layout_is_in_range_but_off_schema() {
        let r = reward(&[C, S, C, S, C, S, C, S]);
        assert_eq!((r.r_len, r.r_range, r.r_schema), (1.0, 1.0, 0.0));
        assert!(close(r.r_fmt, 0.40));
        // One scale where a code belongs: one violation of eight.
        assert!(close(reward(&[S, C, S, S, S, C, S, C]).r_schema, 0.875));
    }

    #[test]
    fn long_tails_lose_length_only_and_go_negative_past_4s() {
        let mut t = vec![S, C, S, C, S, C, S, C, S, C, S, C];
        let r = reward(&t);
        assert!(close(r.r_len, 0.5) && close(r.r_range, 1.0) && close(r.r_schema, 1.0));
        t.extend([42; 8]); // L = 20: r_len = 1 − 12/8, 8 of 20 outside V_act.
        let r = reward(&t);
        assert!(close(r.r_len, -0.5) && close(r.r_range, 0.6) && close(r.r_schema, 1.0));
        assert!(close(r.r_fmt, 0.05 * -0.5 + 0.35 * 0.6 + 0.60));
    }
}
