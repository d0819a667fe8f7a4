//! The paper's Fig. S1 sweep (`eval --sweep-k`): a critic run's planner at K = 1…K_max candidates, refinement on
//! and off, each setting's held-out EPDMS / PDMS beside its measured planning latency, the best-of-K oracle
//! (the upper bound the critic chases) and the baselines.
//!
//! Per scene and K the planner runs as it does in `eval --k K`: one prefill, the greedy plan and K − 1 sampled
//! candidates (sampled candidate j depends on the seed and j only, so a smaller K's candidates are the first
//! ones of a larger K's), scored, then gated with and without refinement. The latency of a setting is the wall
//! time of that observation-to-plan path (encoders, prefill, tails, scoring, the gate and any refinement) on this
//! thread; the observation's rendering is not in it.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use drivestack_pdm::evaluate::{evaluate_with_caches, metric_caches, ScenePlanner, Summary};
use drivestack_pdm::score::V2Options;
use drivestack_raster::CameraRenderer;
use drivestack_scene::dataset::atomic_write;

use crate::error::{Result, TrainError};
use crate::eval::{best_candidates, decode_lists, fit_baselines, map_of, CandidateOptions, EvalInputs, Precomputed};
use crate::observe::{observe, weather_of, ImageRoot, ObservationSpec};
use crate::planner::{is_critic_run, CriticPlanner, PlannerConfig};
use drivestack_pdm::baselines::Baseline;

/// The largest K of the paper's sweep.
pub const DEFAULT_MAX_K: usize = 6;

/// One setting of the sweep.
#[derive(Debug, Clone)]
pub struct SweepRow {
    /// Candidates.
    pub k: usize,
    /// Refinement on.
    pub refine: bool,
    /// The planner's scores over the split.
    pub summary: Summary,
    /// Median planning latency per observation (ms).
    pub latency_ms: f64,
    /// Share of the scenes whose plan was refined.
    pub refined_share: f64,
}

/// The sweep's result.
pub struct SweepReport {
    /// Every (K, refine) setting, K ascending, refinement off first.
    pub rows: Vec<SweepRow>,
    /// The best-of-K oracle per K (the candidate with the best true one-frame EPDMS), K ascending.
    pub oracles: Vec<(usize, Summary)>,
    /// The baselines in [`Baseline::ALL`] order: name and summary.
    pub baselines: Vec<(String, Summary)>,
}

impl SweepReport {
    /// The sweep as a CSV: one line per setting (`k,refine,epdms,pdms,latency_ms,refined_share,oracle_epdms`).
    pub fn csv(&self) -> String {
        let mut out = String::from("k,refine,epdms,pdms,latency_ms,refined_share,oracle_epdms\n");
        for r in &self.rows {
            let oracle = self.oracles.iter().find(|(k, _)| *k == r.k).map_or(f64::NAN, |(_, s)| s.means.score);
            let pdms = r.summary.pdms_v1.map_or_else(String::new, |p| format!("{p:.4}"));
            out.push_str(&format!(
                "{},{},{:.4},{},{:.2},{:.4},{:.4}\n",
                r.k, r.refine, r.summary.means.score, pdms, r.latency_ms, r.refined_share, oracle
            ));
        }
        out
    }

    /// The sweep as a text table, then the baselines' EPDMS.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{:>3} {:>7} {:>7} {:>7} {:>11} {:>8} {:>13}\n",
            "K", "refine", "EPDMS", "PDMS", "latency ms", "refined", "oracle EPDMS"
        );
        for r in &self.rows {
            let oracle = self.oracles.iter().find(|(k, _)| *k == r.k).map_or(f64::NAN, |(_, s)| s.means.score);
            let pdms = r.summary.pdms_v1.map_or_else(|| "-".to_string(), |p| format!("{:.1}", 100.0 * p));
            t += &format!(
                "{:>3} {:>7} {:>7.1} {:>7} {:>11.1} {:>7.0}% {:>13.1}\n",
                r.k,
                if r.refine { "on" } else { "off" },
                100.0 * r.summary.means.score,
                pdms,
                r.latency_ms,
                100.0 * r.refined_share,
                100.0 * oracle
            );
        }
        t += "baselines (EPDMS):";
        for (name, s) in &self.baselines {
            t += &format!(" {name} {:.1};", 100.0 * s.means.score);
        }
        t.pop();
        t.push('\n');
        t
    }

    /// Writes `sweep.csv` and `sweep.txt` into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<Vec<std::path::PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        let csv = dir.join("sweep.csv");
        atomic_write(&csv, self.csv().as_bytes())?;
        let txt = dir.join("sweep.txt");
        atomic_write(&txt, self.table().as_bytes())?;
        Ok(vec![csv, txt])
    }
}

/// How many times [`sweep_k`] calls its `progress` for `scenes` scenes and `max_k`.
pub fn sweep_progress_steps(scenes: usize, max_k: usize) -> u64 {
    // Planning (one per scene and K), the caches, then per scene every planner scored.
    let planners = 2 * max_k + max_k + Baseline::ALL.len();
    (scenes * (max_k + 1 + planners)) as u64
}

/// Runs the sweep for the critic run `checkpoint` on `inputs` for K = 1…`max_k` (`inputs.planner` gives δ_s,
/// the temperature and the grammar switch; `seed` the sampling streams, mixed with the scene's index as `eval`
/// mixes them; `knn` the ego-knn baseline's neighbours).
pub fn sweep_k(
    checkpoint: &Path,
    inputs: &EvalInputs<'_>,
    max_k: usize,
    knn: usize,
    opts: V2Options,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<SweepReport> {
    if max_k == 0 {
        return Err(TrainError::setting("sweep max K", 0, "at least 1"));
    }
    if !is_critic_run(checkpoint) {
        return Err(TrainError::file(
            checkpoint,
            "--sweep-k needs a critic run (`drivestack train critic` writes one)",
        ));
    }
    let EvalInputs { set, train, world_seed, images, planner } = *inputs;
    let p = CriticPlanner::load(checkpoint, PlannerConfig { k: max_k, ..planner })?;
    let spec = ObservationSpec::of(&p.actor.config, false);
    let mut renderer = CameraRenderer::default();
    // Per (K, refine) the plans and latencies; per K the candidates' ids (for the oracle).
    let settings: Vec<(usize, bool)> = (1..=max_k).flat_map(|k| [(k, false), (k, true)]).collect();
    let mut plans: Vec<BTreeMap<String, PlanResult>> = vec![BTreeMap::new(); settings.len()];
    let mut latency: Vec<Vec<f64>> = vec![Vec::new(); settings.len()];
    let mut refined = vec![0usize; settings.len()];
    let mut lists: Vec<Vec<Vec<Vec<u32>>>> = vec![Vec::new(); max_k];
    for (i, scene) in set.scenes.iter().enumerate() {
        let map = map_of(set, scene)?;
        let obs =
            observe(scene, map, &spec, weather_of(world_seed, &scene.log_name), images.map(ImageRoot), &mut renderer)?;
        let scene_seed = crate::eval::scene_seed(seed, i);
        for k in 1..=max_k {
            let t0 = Instant::now();
            let scored = p.scored_candidates(&obs, scene_seed, k)?;
            let shared_ms = t0.elapsed().as_secs_f64() * 1e3;
            lists[k - 1].push(scored.as_ref().map_or_else(Vec::new, |s| s.tokens.clone()));
            for refine in [false, true] {
                let j = 2 * (k - 1) + usize::from(refine);
                let t1 = Instant::now();
                let plan = match &scored {
                    Some(s) => {
                        let c = p.decide(s, k, refine)?;
                        refined[j] += usize::from(c.refined);
                        Ok(c.plan)
                    }
                    None => Err(Arc::new(TrainError::Input(format!("scene {}: no candidate decodes", scene.token)))),
                };
                latency[j].push(shared_ms + t1.elapsed().as_secs_f64() * 1e3);
                plans[j].insert(scene.token.clone(), plan);
            }
            progress();
        }
    }
    let caches = metric_caches(set, progress);
    let oracles: Vec<Precomputed> = (1..=max_k)
        .map(|k| {
            let c = CandidateOptions {
                k,
                sample_only: false,
                temperature: planner.temperature,
                grammar: planner.grammar,
                seed,
            };
            best_candidates(set, &caches, &decode_lists(&p.codebook, &lists[k - 1]), c, opts).0
        })
        .collect();
    let named: Vec<Precomputed> = settings
        .iter()
        .zip(plans)
        .map(|(&(k, refine), plans)| Precomputed {
            name: format!("critic K={k}{}", if refine { " + refine" } else { "" }),
            plans,
        })
        .collect();
    let baselines = fit_baselines(train, knn)?;
    let mut planners: Vec<&dyn ScenePlanner> = named.iter().map(|n| n as &dyn ScenePlanner).collect();
    planners.extend(oracles.iter().map(|o| o as &dyn ScenePlanner));
    planners.extend(baselines.iter().map(|b| b.as_ref()));
    let scores = evaluate_with_caches(set, &caches, &planners, opts, progress);
    let summaries: Vec<Summary> = scores.iter().map(|s| s.summary()).collect();
    let n = set.scenes.len().max(1) as f64;
    let rows = settings
        .iter()
        .enumerate()
        .map(|(j, &(k, refine))| SweepRow {
            k,
            refine,
            summary: summaries[j].clone(),
            latency_ms: median(&mut latency[j]),
            refined_share: refined[j] as f64 / n,
        })
        .collect();
    let oracles = (1..=max_k).map(|k| (k, summaries[settings.len() + k - 1].clone())).collect();
    let baselines = scores[settings.len() + max_k..]
        .iter()
        .zip(&summaries[settings.len() + max_k..])
        .map(|(s, m)| (s.planner.clone(), m.clone()))
        .collect();
    Ok(SweepReport { rows, oracles, baselines })
}

type PlanResult = std::result::Result<Vec<[f64; 3]>, Arc<TrainError>>;

/// The median of `v` (NaN when empty).
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn the_median_of_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }
}
