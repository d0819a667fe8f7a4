//! The navtest-style scene filter: what turns a simulated world into a benchmark on which seeing matters.
//!
//! NAVSIM built navtrain and navtest from raw nuPlan / OpenScene logs the same way (Dauner et al., "NAVSIM:
//! Data-Driven Non-Reactive Autonomous Vehicle Simulation and Benchmarking", NeurIPS 2024 Datasets and
//! Benchmarks, §4): most logged driving is trivial — standing still, or going straight at constant speed — so
//! scenes where the constant-velocity agent already reaches a PDM score of 0.8 or more are dropped, and so are
//! scenes whose human label scores badly (label errors). On the filtered navtest a constant-velocity agent
//! scores PDMS ≈ 0.21, an ego-status MLP ≈ 0.66 and the human 0.948 (the paper's Table 2).
//!
//! Here, per split that [`FilterConfig`] selects (val and test by default, train by setting):
//! 1. a scene whose constant-velocity plan scores EPDMS (by default; PDMS v1 with `metric = "pdms"`, NAVSIM's
//!    own rule, EPDMS then only for 4 s scenes) ≥ `cv_pdms_max` is dropped. EPDMS is the default because v1
//!    has no traffic-light term: by v1 a constant-velocity plan through a yellow that turns red scores as if it
//!    had stayed green, and the v1 filter dropped nearly every yellow-light decision (seed 2, 50 logs: 0 of 16
//!    yellow test scenes kept);
//!    and so is a stationary scene in which the expert stays within 2 m for the whole horizon (the
//!    constant-velocity plan at standstill is then the label itself, whatever PDM-Closed does);
//! 2. a scene whose logged expert plan breaks a multiplier (NC, DAC, DDC or TLC below 1, before the human
//!    filter) is dropped as a label error (low expert progress is not a label error here: it is fixed in the
//!    expert, and the scorer stays navsim-exact);
//! 3. of the scenes left, the stationary ones (ego below 0.2 m/s) are cut to at most `stationary_share` of
//!    the kept scenes, by a seeded choice;
//! 4. a scene the scorer cannot score (no route lane near the ego, …) is dropped and counted.
//!
//! The result, with the settings and the counts of every rule, goes into the dataset manifest.

use crate::config::{FilterConfig, WorldConfig};
use crate::generate::{mix, World};
use drivestack_pdm::baselines::constant_velocity_plan;
use drivestack_pdm::{MetricCache, PreparedCache, V2Options};
use drivestack_scene::{Map, Scene};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// Ego speed below which a scene counts as stationary, m/s (the benchmark card's threshold).
pub use drivestack_pdm::benchmark::STATIONARY_SPEED_MPS as STATIONARY_MPS;

/// A stationary scene whose expert plan ends within this distance stands still for the whole horizon, m.
const START_M: f64 = 2.0;

/// What the filter did to one split.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitFilterCounts {
    /// Scenes before the filter.
    pub before: usize,
    /// Scenes kept.
    pub kept: usize,
    /// Dropped: constant velocity scores at least the threshold.
    pub dropped_constant_velocity: usize,
    /// Dropped: the expert's plan breaks a multiplier.
    pub dropped_label_error: usize,
    /// Dropped: stationary scenes beyond the allowed share.
    pub dropped_stationary: usize,
    /// Dropped: the scorer could not score the scene.
    pub dropped_unscorable: usize,
}

/// The filter's settings and what it did per split (recorded in the dataset manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterReport {
    pub settings: FilterConfig,
    /// Split name → counts, for the filtered splits.
    pub splits: BTreeMap<String, SplitFilterCounts>,
}

/// How one scene fares under the filter's scores.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Verdict {
    /// Kept (stationary or not).
    Keep {
        stationary: bool,
    },
    ConstantVelocity,
    LabelError,
    Unscorable,
}

fn judge(scene: &Scene, map: &Map, cfg: &FilterConfig) -> Verdict {
    let Ok(cache) = MetricCache::from_scene(scene, map) else { return Verdict::Unscorable };
    let Ok(prepared) = PreparedCache::new(&cache) else { return Verdict::Unscorable };
    let cv = constant_velocity_plan(scene.current_frame().ego.velocity.norm());
    let cv_score = if cache.has_v1_horizon() && cfg.metric == crate::config::FilterMetric::Pdms {
        prepared.score_v1(&cv).map(|r| r.pdms)
    } else {
        prepared.score_v2(&cv, V2Options::default()).map(|r| r.epdms)
    };
    let Ok(cv_score) = cv_score else { return Verdict::Unscorable };
    let stationary = scene.current_frame().ego.velocity.norm() < STATIONARY_MPS;
    let expert_end = cache.trajectory.last().map_or(0.0, |p| p[0].hypot(p[1]));
    // Standing still for the whole horizon is what the constant-velocity plan does at standstill: such a
    // scene cannot tell the two apart, whatever the score.
    if cv_score >= cfg.cv_pdms_max || (stationary && expert_end <= START_M) {
        return Verdict::ConstantVelocity;
    }
    if cfg.drop_expert_label_errors {
        let Ok(expert) = prepared.score_v2(&cache.trajectory, V2Options { human_filter: false }) else {
            return Verdict::Unscorable;
        };
        let r = &expert.raw;
        if r.nc < 1.0 || r.dac < 1.0 || r.ddc < 1.0 || r.tlc < 1.0 {
            return Verdict::LabelError;
        }
    }
    Verdict::Keep { stationary }
}

/// Applies the filter of `cfg.filter` to the world's scenes (see the module docs), in parallel over scenes,
/// and records the report in [`World::filter`]; the same world, config and seed always keep the same scenes.
pub fn apply_filter(world: &mut World, cfg: &WorldConfig, seed: u64) -> FilterReport {
    let f = &cfg.filter;
    let maps: Vec<Map> = world.maps.iter().cloned().map(Map::new).collect();
    let mut report = FilterReport { settings: f.clone(), splits: BTreeMap::new() };
    for (split, names) in [("train", &world.splits.train), ("val", &world.splits.val), ("test", &world.splits.test)] {
        if !f.applies_to(split) {
            continue;
        }
        let names: BTreeSet<&String> = names.iter().collect();
        let logs: Vec<usize> = (0..world.logs.len()).filter(|i| names.contains(&world.logs[*i].log_name)).collect();
        let verdicts: Vec<Vec<Verdict>> = logs
            .par_iter()
            .map(|&i| {
                let log = &world.logs[i];
                log.scenes.par_iter().map(|s| judge(s, &maps[log.map_index], f)).collect()
            })
            .collect();
        let mut counts = SplitFilterCounts::default();
        let (mut moving, mut stationary) = (0usize, Vec::new());
        for (li, v) in verdicts.iter().enumerate() {
            for (si, verdict) in v.iter().enumerate() {
                counts.before += 1;
                match verdict {
                    Verdict::Keep { stationary: true } => stationary.push((li, si)),
                    Verdict::Keep { stationary: false } => moving += 1,
                    Verdict::ConstantVelocity => counts.dropped_constant_velocity += 1,
                    Verdict::LabelError => counts.dropped_label_error += 1,
                    Verdict::Unscorable => counts.dropped_unscorable += 1,
                }
            }
        }
        // At most `share` of the kept scenes stationary: s ≤ share · (s + moving).
        let allowed = if f.stationary_share >= 1.0 {
            stationary.len()
        } else {
            ((f.stationary_share * moving as f64) / (1.0 - f.stationary_share)).floor() as usize
        };
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 0x4649_4C54, split.len() as u64));
        stationary.shuffle(&mut rng);
        let kept_stationary: BTreeSet<(usize, usize)> = stationary.iter().take(allowed).copied().collect();
        counts.dropped_stationary = stationary.len().saturating_sub(allowed);
        for (li, &i) in logs.iter().enumerate() {
            let v = &verdicts[li];
            let mut si = 0;
            world.logs[i].scenes.retain(|_| {
                let keep = match v[si] {
                    Verdict::Keep { stationary: false } => true,
                    Verdict::Keep { stationary: true, .. } => kept_stationary.contains(&(li, si)),
                    _ => false,
                };
                si += 1;
                keep
            });
            counts.kept += world.logs[i].scenes.len();
        }
        report.splits.insert(split.to_string(), counts);
    }
    world.filter = Some(report.clone());
    report
}
