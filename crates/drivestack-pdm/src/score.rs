//! The scoring API: a [`PreparedCache`] holds everything shared by the proposals of one metric cache (drivable
//! map index, observations, the simulated PDM-Closed reference and its scores, the human trajectory's scores,
//! the previous frame's simulated plan, the HC history), so scoring N proposals costs N simulations and N
//! evaluations only.
//!
//! Each proposal is scored exactly as navsim's `pdm_score` scores one trajectory: in a call with the PDM-Closed
//! reference as proposal 0 (that pair fixes EP's normaliser, PDMS.md §4.7), then the v2 human penalty filter
//! (§5), extended comfort (§4.10) and the final weights (§1).

use crate::cache::{check_trajectory, AgentTrack, MetricCache};
use crate::centerline::Centerline;
use crate::comfort::{extended_comfort, EcRms};
use crate::context::{DrivableMap, Observation, Version};
use crate::error::{PdmError, Result};
use crate::interp::{history_states, pdm_reference_states, trajectory_reference};
use crate::metrics::{evaluate, ProposalEval};
use crate::simulator::simulate;
use crate::state::{initial_state, State};
use drivestack_scene::geom::Point2;
use rayon::prelude::*;
use std::sync::OnceLock;

/// EP is normalised only when the best masked progress exceeds this (m).
const PROGRESS_THRESHOLD: f64 = 5.0;

/// The v2 sub-scores that take part in the human filter and the final score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V2SubScores {
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub tlc: f64,
    pub ep: f64,
    pub ttc: f64,
    pub lk: f64,
    pub hc: f64,
}

impl V2SubScores {
    /// Column names in navsim's order, with their values.
    pub fn named(&self) -> [(&'static str, f64); 8] {
        [
            ("NC", self.nc),
            ("DAC", self.dac),
            ("DDC", self.ddc),
            ("TLC", self.tlc),
            ("EP", self.ep),
            ("TTC", self.ttc),
            ("LK", self.lk),
            ("HC", self.hc),
        ]
    }
    fn columns_mut(&mut self) -> [&mut f64; 8] {
        [
            &mut self.nc,
            &mut self.dac,
            &mut self.ddc,
            &mut self.tlc,
            &mut self.ep,
            &mut self.ttc,
            &mut self.lk,
            &mut self.hc,
        ]
    }
    /// NC·DAC·DDC·TLC (`multiplicative_metrics_prod`).
    pub fn multiplicative(&self) -> f64 {
        self.nc * self.dac * self.ddc * self.tlc
    }
    /// `multiplicative · (5·EP + 5·TTC + 2·LK + 2·HC [+ 2·EC]) / Σw` (EC's weight dropped when `ec` is None).
    pub fn epdms(&self, ec: Option<f64>) -> f64 {
        let (num, den) = match ec {
            Some(ec) => (5.0 * self.ep + 5.0 * self.ttc + 2.0 * self.lk + 2.0 * self.hc + 2.0 * ec, 16.0),
            None => (5.0 * self.ep + 5.0 * self.ttc + 2.0 * self.lk + 2.0 * self.hc, 14.0),
        };
        self.multiplicative() * num / den
    }
}

/// Result of scoring one trajectory with EPDMS (v2).
#[derive(Debug, Clone, PartialEq)]
pub struct V2Result {
    /// The sub-scores the final score uses (after the human filter when it applied).
    pub scores: V2SubScores,
    /// The scorer's own values (human filter off).
    pub raw: V2SubScores,
    /// Two-frame extended comfort, None without an adjacent previous frame.
    pub ec: Option<f64>,
    pub ec_rms: Option<EcRms>,
    /// `multiplicative_metrics_prod` of [`V2Result::scores`].
    pub multiplicative: f64,
    /// The benchmark score (EC weight dropped when EC is None, as the one-stage script does).
    pub epdms: f64,
    /// The same without EC (/14).
    pub epdms_no_ec: f64,
    /// navsim's `pdm_score` column: raw sub-scores, no EC, not recomputed by the filter.
    pub pdm_score_column: f64,
    /// Sub-scores the filter set to 1.
    pub human_filter_changed: Vec<&'static str>,
    /// Internals (ego areas, collision steps, progress, comfort checks).
    pub eval: ProposalEval,
    /// The 41 simulated states.
    pub states: Vec<State>,
}

/// Result of scoring one trajectory with PDMS (v1).
#[derive(Debug, Clone, PartialEq)]
pub struct V1Result {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub c: f64,
    pub ep: f64,
    pub ddc: f64,
    /// `NC·DAC·(5·EP + 5·TTC + 2·C + 0·DDC) / 12`.
    pub pdms: f64,
    pub eval: ProposalEval,
    pub states: Vec<State>,
}

/// Options of v2 scoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct V2Options {
    /// Apply the human penalty filter (navsim's yaml default: on). It only acts on ORIGINAL scenes (those with
    /// a human trajectory).
    pub human_filter: bool,
}

impl Default for V2Options {
    fn default() -> Self {
        Self { human_filter: true }
    }
}

/// One metric version's shared preprocessing.
#[derive(Debug, Clone)]
struct VersionContext {
    obs: Observation,
    pdm: ProposalEval,
}

/// Everything shared by the proposals of one metric cache.
#[derive(Debug, Clone)]
pub struct PreparedCache {
    t0_us: i64,
    initial: State,
    map: DrivableMap,
    centerline: Centerline,
    history: Option<Vec<State>>,
    pdm_states: Vec<State>,
    v2: VersionContext,
    /// v1 context, built on first use (None when the agents lack the 51 steps v1 needs).
    v1: OnceLock<Option<VersionContext>>,
    v1_agents: Vec<AgentTrack>,
    human: Option<V2SubScores>,
    prev_states: Option<Vec<State>>,
    prev_gap_us: i64,
    model_trajectory: Vec<[f64; 3]>,
}

/// Simulates an ego-local 8-pose trajectory (validated; errors name it `field`) from `initial` at `t0_us` → 41
/// states.
fn simulate_trajectory(field: &str, t0_us: i64, initial: &State, trajectory: &[[f64; 3]]) -> Result<Vec<State>> {
    check_trajectory(trajectory, field)?;
    let r = trajectory_reference(t0_us, initial, trajectory);
    simulate(initial, &r).ok_or_else(|| sim_error(field))
}

/// Simulates a trajectory for `cache`'s ego without preparing the rest of the cache (what EC needs of the
/// previous frame).
pub fn simulate_for_cache(cache: &MetricCache, trajectory: &[[f64; 3]]) -> Result<Vec<State>> {
    simulate_trajectory("trajectory", cache.t0_us, &initial_state(&cache.ego), trajectory)
}

fn sim_error(field: &str) -> PdmError {
    PdmError::invalid(field, "the simulator has no solution for these poses (non-finite values)")
}

/// EP of a proposal against the pair's normaliser (§4.7).
pub(crate) fn ep_v2(raw: f64, norm: f64) -> f64 {
    if norm > PROGRESS_THRESHOLD {
        (raw / norm).clamp(0.0, 1.0)
    } else {
        1.0
    }
}

fn ep_v1(raw: f64, mult: f64, norm: f64) -> f64 {
    if norm > PROGRESS_THRESHOLD {
        raw * mult / norm
    } else if mult == 0.0 {
        0.0
    } else {
        1.0
    }
}

pub(crate) fn v2_subscores(e: &ProposalEval, ep: f64) -> V2SubScores {
    V2SubScores { nc: e.nc, dac: e.dac, ddc: e.ddc, tlc: e.tlc, ep, ttc: e.ttc, lk: e.lk, hc: e.comfort }
}

impl PreparedCache {
    /// Builds the shared state of `cache` (validating it first). Simulates and scores the PDM-Closed
    /// reference, the human trajectory (v2 filter) and the previous frame's plan.
    pub fn new(cache: &MetricCache) -> Result<Self> {
        cache.validate()?;
        let initial = initial_state(&cache.ego);
        let history = cache.ego_history.as_ref().map(|h| history_states(cache.t0_us, h));
        // Independent parts run side by side (results do not depend on how rayon schedules them): the map
        // index and observation on one side, the three simulations on the other.
        let ((map, obs2), (pdm_states, human_states, prev)) = rayon::join(
            || rayon::join(|| DrivableMap::new(cache), || Observation::new(cache, Version::V2, &initial)),
            || {
                let pdm_ref = pdm_reference_states(cache.t0_us, &initial, &cache.pdm_reference);
                let pdm = simulate(&initial, &pdm_ref).ok_or_else(|| sim_error("pdm_reference"));
                let human = cache
                    .human_trajectory
                    .as_ref()
                    .map(|h| simulate_trajectory("human_trajectory", cache.t0_us, &initial, h));
                let prev = cache.prev.as_ref().map(|p| {
                    let pi = initial_state(&p.ego);
                    simulate_trajectory("prev.trajectory", p.t0_us, &pi, &p.trajectory)
                        .map(|s| (s, cache.t0_us - p.t0_us))
                });
                (pdm, human, prev)
            },
        );
        let pdm_states = pdm_states?;
        let human_states = human_states.transpose()?;
        let (prev_states, prev_gap_us) = match prev.transpose()? {
            Some((s, gap)) => (Some(s), gap),
            None => (None, 0),
        };
        let centerline = Centerline::new(cache.centerline.iter().map(|p| Point2::new(p[0], p[1])).collect());
        let (pdm2, human) = rayon::join(
            || evaluate(&pdm_states, &map, &obs2, &centerline, history.as_deref(), Version::V2),
            || {
                human_states.as_ref().map(|s| {
                    // Scored alone (single proposal, no history): EP normalised against itself.
                    let e = evaluate(s, &map, &obs2, &centerline, None, Version::V2);
                    let norm = e.progress_raw * e.multiplicative(Version::V2);
                    v2_subscores(&e, ep_v2(e.progress_raw, norm))
                })
            },
        );
        let v1_agents = if cache.has_v1_horizon() { cache.agents.clone() } else { Vec::new() };
        let has_v1 = cache.has_v1_horizon();
        Ok(Self {
            t0_us: cache.t0_us,
            initial,
            map,
            centerline,
            history,
            pdm_states,
            v2: VersionContext { obs: obs2, pdm: pdm2 },
            v1: if has_v1 { OnceLock::new() } else { OnceLock::from(None) },
            v1_agents,
            human,
            prev_states,
            prev_gap_us,
            model_trajectory: cache.trajectory.clone(),
        })
    }

    fn v1(&self) -> Option<&VersionContext> {
        self.v1
            .get_or_init(|| {
                let obs = Observation::from_agents(&self.v1_agents, Version::V1, &self.initial);
                let pdm = evaluate(&self.pdm_states, &self.map, &obs, &self.centerline, None, Version::V1);
                Some(VersionContext { obs, pdm })
            })
            .as_ref()
    }

    /// The cache's own model trajectory (`trajectory`).
    pub fn cache_trajectory(&self) -> &[[f64; 3]] {
        &self.model_trajectory
    }
    /// The simulated PDM-Closed reference.
    pub fn pdm_states(&self) -> &[State] {
        &self.pdm_states
    }
    /// The PDM-Closed reference's v2 evaluation (proposal 0).
    pub fn pdm_eval_v2(&self) -> &ProposalEval {
        &self.v2.pdm
    }
    /// The PDM-Closed reference's v1 evaluation, when the cache has the v1 horizon.
    pub fn pdm_eval_v1(&self) -> Option<&ProposalEval> {
        self.v1().map(|v| &v.pdm)
    }
    /// The human trajectory's own v2 sub-scores (ORIGINAL scenes).
    pub fn human_scores(&self) -> Option<&V2SubScores> {
        self.human.as_ref()
    }
    /// The previous frame's simulated plan (EC input).
    pub fn prev_states(&self) -> Option<&[State]> {
        self.prev_states.as_deref()
    }
    /// The HC history states.
    pub fn history(&self) -> Option<&[State]> {
        self.history.as_deref()
    }
    /// Tracks dropped by v2 log replay (box overlapping the ego at t = 0).
    pub fn dropped_initial_overlap_tracks(&self) -> &[String] {
        &self.v2.obs.dropped
    }
    /// Token of a track index in [`ProposalEval::contacts`].
    pub fn track_token(&self, version: Version, track: u32) -> Option<&str> {
        let obs = match version {
            Version::V2 => &self.v2.obs,
            Version::V1 => &self.v1()?.obs,
        };
        obs.tracks.get(track as usize).map(|t| t.token.as_str())
    }

    /// Simulates an ego-local 8-pose trajectory (validated) → 41 states.
    pub fn simulate(&self, trajectory: &[[f64; 3]]) -> Result<Vec<State>> {
        simulate_trajectory("trajectory", self.t0_us, &self.initial, trajectory)
    }

    /// EPDMS of one trajectory (navsim main; PDMS.md §1.2).
    pub fn score_v2(&self, trajectory: &[[f64; 3]], opts: V2Options) -> Result<V2Result> {
        let states = self.simulate(trajectory)?;
        Ok(self.score_v2_states(states, opts))
    }

    /// EPDMS of already simulated states (41), with the cache's own previous frame (if any) for EC.
    pub fn score_v2_states(&self, states: Vec<State>, opts: V2Options) -> V2Result {
        let prev = self.prev_states.as_deref().map(|p| (p, self.prev_gap_us));
        self.score_v2_states_with_prev(states, prev, opts)
    }

    /// EPDMS of already simulated states (41) with EC against `prev`: the previous frame's simulated plan and
    /// the time from that frame to this one (µs) — in place of the cache's own `prev`, so that an evaluation of
    /// many planners prepares each scene once and pairs frames itself.
    pub fn score_v2_states_with_prev(
        &self,
        states: Vec<State>,
        prev: Option<(&[State], i64)>,
        opts: V2Options,
    ) -> V2Result {
        let e = evaluate(&states, &self.map, &self.v2.obs, &self.centerline, self.history.as_deref(), Version::V2);
        let pdm = &self.v2.pdm;
        let norm =
            (pdm.progress_raw * pdm.multiplicative(Version::V2)).max(e.progress_raw * e.multiplicative(Version::V2));
        let raw = v2_subscores(&e, ep_v2(e.progress_raw, norm));
        let mut scores = raw;
        let mut changed = Vec::new();
        if let (true, Some(h)) = (opts.human_filter, &self.human) {
            for ((name, hv), m) in h.named().into_iter().zip(scores.columns_mut()) {
                if hv == 0.0 {
                    if *m != 1.0 {
                        changed.push(name);
                    }
                    *m = 1.0;
                }
            }
        }
        let ec_rms = prev.and_then(|(p, gap_us)| extended_comfort(&states, p, gap_us));
        let ec = ec_rms.map(|r| r.score());
        V2Result {
            multiplicative: scores.multiplicative(),
            epdms: scores.epdms(ec),
            epdms_no_ec: scores.epdms(None),
            pdm_score_column: raw.epdms(None),
            scores,
            raw,
            ec,
            ec_rms,
            human_filter_changed: changed,
            eval: e,
            states,
        }
    }

    /// PDMS of one trajectory (navsim v1.1; PDMS.md §1.1). Errors when the agents lack the 51 steps v1 needs.
    pub fn score_v1(&self, trajectory: &[[f64; 3]]) -> Result<V1Result> {
        let states = self.simulate(trajectory)?;
        self.score_v1_states(states)
    }

    /// PDMS of already simulated states (41).
    pub fn score_v1_states(&self, states: Vec<State>) -> Result<V1Result> {
        let v1 = self.v1().ok_or_else(|| {
            PdmError::invalid("agents[].states", "v1 needs 51 agent states (t = 0 … 5.0 s) for every agent")
        })?;
        let e = evaluate(&states, &self.map, &v1.obs, &self.centerline, None, Version::V1);
        let pm = v1.pdm.multiplicative(Version::V1);
        let mm = e.multiplicative(Version::V1);
        let norm = (v1.pdm.progress_raw * pm).max(e.progress_raw * mm);
        let ep = ep_v1(e.progress_raw, mm, norm);
        let pdms = e.nc * e.dac * (5.0 * ep + 5.0 * e.ttc + 2.0 * e.comfort + 0.0 * e.ddc) / 12.0;
        Ok(V1Result { nc: e.nc, dac: e.dac, ttc: e.ttc, c: e.comfort, ep, ddc: e.ddc, pdms, eval: e, states })
    }

    /// v1 EP of the PDM reference itself (proposal 0 of the pair with `model`), for diagnostics.
    pub fn pdm_ep_v1(&self, model: &ProposalEval) -> Option<f64> {
        let v1 = self.v1()?;
        let pm = v1.pdm.multiplicative(Version::V1);
        let norm = (v1.pdm.progress_raw * pm).max(model.progress_raw * model.multiplicative(Version::V1));
        Some(ep_v1(v1.pdm.progress_raw, pm, norm))
    }

    /// v2 sub-scores of the PDM reference in the pair with `model` (its EP depends on the model).
    pub fn pdm_scores_v2(&self, model: &ProposalEval) -> V2SubScores {
        let p = &self.v2.pdm;
        let norm = (p.progress_raw * p.multiplicative(Version::V2))
            .max(model.progress_raw * model.multiplicative(Version::V2));
        v2_subscores(p, ep_v2(p.progress_raw, norm))
    }

    /// Scores N trajectories against this cache in one call (shared preprocessing; each proposal is scored as
    /// navsim scores it alone), in parallel on rayon's pool. Results keep the input order and do not depend on
    /// the thread count; the lowest-index bad trajectory is the error, naming its index (`trajectories[i]…`).
    pub fn score_v2_batch(&self, trajectories: &[Vec<[f64; 3]>], opts: V2Options) -> Result<Vec<V2Result>> {
        let results: Vec<Result<V2Result>> = trajectories
            .par_iter()
            .enumerate()
            .map(|(i, t)| self.score_v2(t, opts).map_err(|e| prefix_index(e, i)))
            .collect();
        results.into_iter().collect()
    }

    /// v1 counterpart of [`PreparedCache::score_v2_batch`].
    pub fn score_v1_batch(&self, trajectories: &[Vec<[f64; 3]>]) -> Result<Vec<V1Result>> {
        self.v1();
        let results: Vec<Result<V1Result>> = trajectories
            .par_iter()
            .enumerate()
            .map(|(i, t)| self.score_v1(t).map_err(|e| prefix_index(e, i)))
            .collect();
        results.into_iter().collect()
    }
}

fn prefix_index(e: PdmError, i: usize) -> PdmError {
    match e {
        PdmError::Invalid { file, field, message } => {
            let field = field.strip_prefix("trajectory").map(|r| format!("trajectories[{i}]{r}")).unwrap_or(field);
            PdmError::Invalid { file, field, message }
        }
        other => other,
    }
}
