//! Two-stage pseudo-simulation aggregation (navhard_two_stage, warmup, private_test_hard; PDMS.md §6): the
//! benchmark score of already scored stage results.
//!
//! One mapping entry holds the stage-1 "now" token (t = 0 s) and "prev" token (t = −0.5 s) and the stage-2
//! pairs `(now_i, prev_i)` pre-rolled from them. Each stage-2 "now" token is weighted by how close its start
//! point lies to the stage-1 "now" token's planned endpoint, `wᵢ = exp(−‖endpoint − startᵢ‖² / (2σ²))` with
//! σ² = 0.1 m², normalised to sum 1 (uniform 1/N when the sum is ≈ 0 or NaN); the "prev" tokens likewise
//! against the stage-1 "prev" token. For every score column, stage 2 is the weighted sum `S2 = Σ wᵢ·xᵢ`, a
//! group is `S1·S2`, an entry is `(group_now + group_prev) / 2` and the benchmark value is the mean over
//! entries (`extended_pdm_score_combined`).
//!
//! This module aggregates given stage results only: scoring the stage-2 scenes needs the reactive IDM traffic
//! policy, which this crate does not have yet (log replay only).

use crate::error::{PdmError, Result};
use crate::savgol::{np_mean, np_sum};
use crate::score::V2Result;

/// σ² of the pseudo-closed-loop weights (m²).
pub const SIGMA_SQUARED: f64 = 0.1;

/// `np.isclose(sum, 0)`: |sum| ≤ atol (1e-8; the relative term vanishes at 0).
const WEIGHT_SUM_ATOL: f64 = 1e-8;

/// The score columns of one scored token (navsim's per-token row): the v2 sub-scores, EC and the final score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageScores {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub tlc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub lk: f64,
    pub hc: f64,
    /// Two-frame extended comfort (two-stage scoring requires it).
    pub ec: f64,
    /// The token's final EPDMS (EC included).
    pub score: f64,
}

impl StageScores {
    /// Column names in navsim's order.
    pub const NAMES: [&'static str; 10] = [
        "no_at_fault_collisions",
        "drivable_area_compliance",
        "driving_direction_compliance",
        "traffic_light_compliance",
        "ego_progress",
        "time_to_collision_within_bound",
        "lane_keeping",
        "history_comfort",
        "two_frame_extended_comfort",
        "score",
    ];

    pub fn columns(&self) -> [f64; 10] {
        [self.nc, self.dac, self.ddc, self.tlc, self.ep, self.ttc, self.lk, self.hc, self.ec, self.score]
    }

    pub fn from_columns(c: [f64; 10]) -> Self {
        let [nc, dac, ddc, tlc, ep, ttc, lk, hc, ec, score] = c;
        Self { nc, dac, ddc, tlc, ep, ttc, lk, hc, ec, score }
    }

    /// The columns of a v2 result (after the human filter). `None` without EC: the two-stage script asserts
    /// that every token has its previous frame.
    pub fn from_v2(r: &V2Result) -> Option<Self> {
        let s = &r.scores;
        let ec = r.ec?;
        Some(Self {
            nc: s.nc,
            dac: s.dac,
            ddc: s.ddc,
            tlc: s.tlc,
            ep: s.ep,
            ttc: s.ttc,
            lk: s.lk,
            hc: s.hc,
            ec,
            score: r.epdms,
        })
    }

    fn zip(&self, o: &Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let (a, b) = (self.columns(), o.columns());
        Self::from_columns(std::array::from_fn(|i| f(a[i], b[i])))
    }
}

/// A scored stage-1 token: its scores and the absolute (x, y) of its planned (not simulated) last pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstStageRow {
    pub scores: StageScores,
    pub endpoint: [f64; 2],
}

/// A scored stage-2 token: its scores and its initial rear-axle position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondStageRow {
    pub scores: StageScores,
    pub start_point: [f64; 2],
}

/// One mapping entry `[orig_token, prev_token, [[stage2_now_i, stage2_prev_i], …]]` with its scored rows.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoStageEntry {
    pub now: FirstStageRow,
    pub prev: FirstStageRow,
    /// `(now_i, prev_i)` pairs (at least one).
    pub second_stage: Vec<(SecondStageRow, SecondStageRow)>,
}

/// The pseudo-closed-loop weights of stage-2 tokens starting at `starts` for a stage-1 plan ending at
/// `endpoint`: Gaussian in the distance, normalised; uniform when the sum is ≈ 0 (every start far away) or
/// NaN (a non-finite point). Empty for no starts.
pub fn pseudo_closed_loop_weights(endpoint: [f64; 2], starts: &[[f64; 2]]) -> Vec<f64> {
    let raw: Vec<f64> = starts
        .iter()
        .map(|s| {
            let d = ((endpoint[0] - s[0]).powi(2) + (endpoint[1] - s[1]).powi(2)).sqrt();
            (-(d * d) / (2.0 * SIGMA_SQUARED)).exp()
        })
        .collect();
    let sum = np_sum(&raw);
    if sum.is_nan() || sum.abs() <= WEIGHT_SUM_ATOL {
        return vec![1.0 / starts.len() as f64; starts.len()];
    }
    raw.into_iter().map(|w| w / sum).collect()
}

/// `Σ wᵢ·xᵢ` per column (numpy's summation order).
fn weighted(rows: &[StageScores], w: &[f64]) -> StageScores {
    let cols: Vec<[f64; 10]> = rows.iter().map(StageScores::columns).collect();
    StageScores::from_columns(std::array::from_fn(|c| {
        let terms: Vec<f64> = cols.iter().zip(w).map(|(r, wi)| r[c] * wi).collect();
        np_sum(&terms)
    }))
}

/// The aggregation of one mapping entry, with its intermediate values.
#[derive(Debug, Clone, PartialEq)]
pub struct EntryAggregate {
    pub weights_now: Vec<f64>,
    pub weights_prev: Vec<f64>,
    /// Weighted stage-2 columns (S2) for the "now" and "prev" halves.
    pub stage2_now: StageScores,
    pub stage2_prev: StageScores,
    /// S1·S2 per half.
    pub group_now: StageScores,
    pub group_prev: StageScores,
    /// `(group_now + group_prev) / 2`.
    pub combined: StageScores,
}

/// Aggregates one entry. Errors when it has no stage-2 pair.
pub fn aggregate_entry(e: &TwoStageEntry) -> Result<EntryAggregate> {
    if e.second_stage.is_empty() {
        return Err(PdmError::invalid("second_stage", "a two-stage entry needs at least one stage-2 pair"));
    }
    let now_rows: Vec<StageScores> = e.second_stage.iter().map(|(n, _)| n.scores).collect();
    let prev_rows: Vec<StageScores> = e.second_stage.iter().map(|(_, p)| p.scores).collect();
    let now_starts: Vec<[f64; 2]> = e.second_stage.iter().map(|(n, _)| n.start_point).collect();
    let prev_starts: Vec<[f64; 2]> = e.second_stage.iter().map(|(_, p)| p.start_point).collect();
    let weights_now = pseudo_closed_loop_weights(e.now.endpoint, &now_starts);
    let weights_prev = pseudo_closed_loop_weights(e.prev.endpoint, &prev_starts);
    let stage2_now = weighted(&now_rows, &weights_now);
    let stage2_prev = weighted(&prev_rows, &weights_prev);
    let group_now = e.now.scores.zip(&stage2_now, |a, b| a * b);
    let group_prev = e.prev.scores.zip(&stage2_prev, |a, b| a * b);
    let combined = group_now.zip(&group_prev, |a, b| (a + b) / 2.0);
    Ok(EntryAggregate { weights_now, weights_prev, stage2_now, stage2_prev, group_now, group_prev, combined })
}

/// The two-stage benchmark over all entries.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoStageSummary {
    pub entries: Vec<EntryAggregate>,
    /// Mean over entries of [`EntryAggregate::combined`]: the benchmark value (`score` column =
    /// `extended_pdm_score_combined`).
    pub combined: StageScores,
    /// Stage-wise means over entries: stage 1 = mean of `(S1_now + S1_prev) / 2`, stage 2 = mean of
    /// `(S2_now + S2_prev) / 2`.
    pub stage1: StageScores,
    pub stage2: StageScores,
}

fn mean_of(rows: impl Iterator<Item = StageScores>) -> StageScores {
    let cols: Vec<[f64; 10]> = rows.map(|r| r.columns()).collect();
    StageScores::from_columns(std::array::from_fn(|c| np_mean(&cols.iter().map(|r| r[c]).collect::<Vec<_>>())))
}

/// Aggregates every entry. Errors when there is none or an entry has no stage-2 pair (naming its index).
pub fn aggregate(entries: &[TwoStageEntry]) -> Result<TwoStageSummary> {
    if entries.is_empty() {
        return Err(PdmError::invalid("entries", "two-stage aggregation needs at least one mapping entry"));
    }
    let aggs = entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            aggregate_entry(e).map_err(|_| {
                PdmError::invalid(format!("entries[{i}].second_stage"), "a two-stage entry needs a stage-2 pair")
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let combined = mean_of(aggs.iter().map(|a| a.combined));
    let stage1 = mean_of(entries.iter().map(|e| e.now.scores.zip(&e.prev.scores, |a, b| (a + b) / 2.0)));
    let stage2 = mean_of(aggs.iter().map(|a| a.stage2_now.zip(&a.stage2_prev, |x, y| (x + y) / 2.0)));
    Ok(TwoStageSummary { entries: aggs, combined, stage1, stage2 })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(v: f64) -> StageScores {
        StageScores::from_columns([v; 10])
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12
    }

    #[test]
    fn weights_are_a_normalised_gaussian_of_the_distance() {
        // d² = 0 and 0.01: exp(0), exp(−0.05), normalised (values from an independent computation).
        let w = pseudo_closed_loop_weights([0.0, 0.0], &[[0.0, 0.0], [0.1, 0.0]]);
        assert!(close(w[0], 0.5124973964842103) && close(w[1], 0.48750260351578967), "{w:?}");
        // d² = 0.25, 0.01, 0.04 around (10, 20).
        let w = pseudo_closed_loop_weights([10.0, 20.0], &[[10.3, 20.4], [10.0, 19.9], [9.8, 20.0]]);
        let expect = [0.13931907444150074, 0.46255561671321943, 0.39812530884527975];
        assert!(w.iter().zip(expect).all(|(a, b)| close(*a, b)), "{w:?}");
        assert!(close(w.iter().sum::<f64>(), 1.0));
    }

    #[test]
    fn far_or_non_finite_starts_give_uniform_weights() {
        // 10 m away: exp(−500) ≈ 7e-218 each, a sum ≈ 0 → uniform.
        let w = pseudo_closed_loop_weights([0.0, 0.0], &[[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0], [0.0, -10.0]]);
        assert_eq!(w, vec![0.25; 4]);
        let w = pseudo_closed_loop_weights([f64::NAN, 0.0], &[[0.0, 0.0], [0.1, 0.0]]);
        assert_eq!(w, vec![0.5; 2]);
        // One near start among far ones takes all the weight.
        let w = pseudo_closed_loop_weights([0.0, 0.0], &[[10.0, 0.0], [0.0, 0.0]]);
        assert!(w[0] < 1e-200 && close(w[1], 1.0));
    }

    fn second(score: f64, start: [f64; 2]) -> SecondStageRow {
        SecondStageRow { scores: uniform(score), start_point: start }
    }

    #[test]
    fn one_entry_by_hand() {
        // Now: S1 = 0.8; stage-2 now starts equidistant from the endpoint (weights ½, ½) with 0.5 and 1.0 →
        // S2 = 0.75, group 0.6. Prev: S1 = 0.9; stage-2 prev far from its endpoint (uniform ½, ½) with 1.0 and
        // 0.0 → S2 = 0.5, group 0.45. Entry = (0.6 + 0.45) / 2 = 0.525.
        let e = TwoStageEntry {
            now: FirstStageRow { scores: uniform(0.8), endpoint: [5.0, 5.0] },
            prev: FirstStageRow { scores: uniform(0.9), endpoint: [1.0, 1.0] },
            second_stage: vec![
                (second(0.5, [5.1, 5.0]), second(1.0, [50.0, 0.0])),
                (second(1.0, [4.9, 5.0]), second(0.0, [-50.0, 0.0])),
            ],
        };
        let a = aggregate_entry(&e).expect("entry");
        assert!(a.weights_now.iter().all(|w| close(*w, 0.5)) && a.weights_prev == vec![0.5, 0.5]);
        assert!(close(a.stage2_now.score, 0.75) && close(a.group_now.score, 0.6));
        assert!(close(a.stage2_prev.score, 0.5) && close(a.group_prev.score, 0.45));
        assert!(a.combined.columns().iter().all(|&v| close(v, 0.525)), "{:?}", a.combined);
    }

    #[test]
    fn columns_are_aggregated_separately_and_entries_averaged() {
        let mut s1 = uniform(1.0);
        s1.ep = 0.5;
        s1.score = 0.7;
        let mut s2 = uniform(1.0);
        s2.nc = 0.0;
        s2.score = 0.0;
        let single = |now: StageScores, two: StageScores| TwoStageEntry {
            now: FirstStageRow { scores: now, endpoint: [0.0, 0.0] },
            prev: FirstStageRow { scores: now, endpoint: [0.0, 0.0] },
            second_stage: vec![(
                SecondStageRow { scores: two, start_point: [0.0, 0.0] },
                SecondStageRow { scores: two, start_point: [0.0, 0.0] },
            )],
        };
        // Entry A: stage 1 has EP ½ and score 0.7, stage 2 is perfect → combined EP ½, score 0.7, NC 1.
        // Entry B: perfect stage 1, stage 2 collides (NC 0, score 0) → combined NC 0, score 0, EP 1.
        let r = aggregate(&[single(s1, uniform(1.0)), single(uniform(1.0), s2)]).expect("two entries");
        assert!(close(r.entries[0].combined.ep, 0.5) && close(r.entries[0].combined.score, 0.7));
        assert!(close(r.entries[1].combined.nc, 0.0) && close(r.entries[1].combined.ep, 1.0));
        assert!(close(r.combined.score, 0.35) && close(r.combined.nc, 0.5) && close(r.combined.ep, 0.75));
        assert!(close(r.stage1.score, 0.85) && close(r.stage1.ep, 0.75) && close(r.stage1.nc, 1.0));
        assert!(close(r.stage2.score, 0.5) && close(r.stage2.nc, 0.5) && close(r.stage2.ep, 1.0));
    }

    #[test]
    fn empty_inputs_are_errors() {
        assert!(aggregate(&[]).is_err());
        let e = TwoStageEntry {
            now: FirstStageRow { scores: uniform(1.0), endpoint: [0.0, 0.0] },
            prev: FirstStageRow { scores: uniform(1.0), endpoint: [0.0, 0.0] },
            second_stage: Vec::new(),
        };
        let err = aggregate(&[e]).expect_err("no stage-2 pair");
        assert!(err.to_string().contains("entries[0].second_stage"), "{err}");
        assert!(pseudo_closed_loop_weights([0.0, 0.0], &[]).is_empty());
    }
}
