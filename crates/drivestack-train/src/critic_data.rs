//! Stage 3's candidate data (paper §3.5, "Self-Critic: Scoring and Refinement"): several checkpoints of the
//! actor's run plan every `stride`-th training scene — greedily and by sampling — each candidate is scored by the
//! NAVSIM scorer (PDMS, the paper's target; EPDMS without EC kept beside it), and only observations with at
//! least `min_candidates` distinct candidates and a clear best-to-worst PDMS gap are kept (the paper drops about
//! 60 %). The environment tokens the heads read come from the prefill of the actor the critic will serve (the
//! run's newest checkpoint), once per observation.
//!
//! Values the paper leaves open, chosen here and settings: candidates per checkpoint (the greedy plan and 2
//! sampled ones at T = 1 under the action grammar, so every candidate decodes), the newest 3 checkpoints, the
//! PDMS gap 0.2, every 2nd training scene.
//!
//! Stored once in a directory: `candidates.json` (`{"format": "drivestack-critic-data", "version": 1, …}`: the
//! settings, the counts and per observation its scene token, candidate trajectories, PDMS, EPDMS and source
//! checkpoint) and `env.safetensors` (tensor `env.<i>` `[N_env, D]` per kept observation), each written
//! atomically, the JSON last.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use drivestack_model::actor::checkpoint::load_tokenizer;
use drivestack_model::actor::{ActionDecoding, Actor};
use drivestack_model::cpu_device;
use drivestack_model::weights::{read_safetensors, write_safetensors, StoreDtype};
use drivestack_model::HostTensor;
use drivestack_pdm::score::V2Options;
use drivestack_pdm::{MetricCache, PreparedCache};
use drivestack_tokenizer::ActionTokenizer;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};
use crate::eval::resolve_checkpoint;
use crate::grpo::{candidate_plan, driving_scores};
use crate::run::{write_json, ACTOR_DIR, CHECKPOINTS_DIR};
use crate::sample::{build_samples, SceneSource};

/// The `format` value of `candidates.json`.
pub const CRITIC_DATA_FORMAT: &str = "drivestack-critic-data";
/// The `version` this build writes and reads.
pub const CRITIC_DATA_VERSION: u32 = 1;
/// The description file (written last).
pub const CANDIDATES_JSON: &str = "candidates.json";
/// The environment tokens.
pub const ENV_TENSORS: &str = "env.safetensors";

/// How candidate data is made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CriticDataConfig {
    /// The newest this many checkpoints of the actor's run sample candidates.
    pub checkpoints: usize,
    /// Sampled candidates per checkpoint (beside its greedy plan).
    pub sampled: usize,
    /// Sampling temperature.
    pub temperature: f64,
    /// Keep an observation with at least this many distinct candidates…
    pub min_candidates: usize,
    /// …whose best and worst PDMS differ by at least this.
    pub min_gap: f64,
    /// Every `stride`-th training scene.
    pub stride: usize,
    /// The split the candidates come from.
    pub split: String,
    /// Seed of the sampling streams.
    pub seed: u64,
    /// Stop planning after this many minutes: the observations planned by then (in scene order) are the data
    /// (`None`: every `stride`-th scene; a time-budgeted pipeline such as `demo` sets it).
    pub max_minutes: Option<f64>,
}

impl Default for CriticDataConfig {
    fn default() -> Self {
        CriticDataConfig {
            checkpoints: 3,
            sampled: 2,
            temperature: 1.0,
            min_candidates: 3,
            min_gap: 0.2,
            stride: 2,
            split: "train".into(),
            seed: 11,
            max_minutes: None,
        }
    }
}

impl CriticDataConfig {
    /// Checks the settings; the error names the setting.
    pub fn validate(&self) -> Result<()> {
        if self.checkpoints == 0 {
            return Err(TrainError::setting("data.checkpoints", 0, "at least 1"));
        }
        if self.min_candidates < 2 {
            return Err(TrainError::setting("data.min_candidates", self.min_candidates, "at least 2 (a ranking)"));
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            return Err(TrainError::setting("data.temperature", self.temperature, "a finite value > 0"));
        }
        if !(self.min_gap.is_finite() && (0.0..=1.0).contains(&self.min_gap)) {
            return Err(TrainError::setting("data.min_gap", self.min_gap, "a value in [0, 1]"));
        }
        if self.stride == 0 {
            return Err(TrainError::setting("data.stride", 0, "at least 1"));
        }
        if let Some(m) = self.max_minutes {
            if !(m.is_finite() && m > 0.0) {
                return Err(TrainError::setting("data.max_minutes", m, "a finite value > 0"));
            }
        }
        Ok(())
    }
}

/// One kept observation's candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandidateSet {
    /// The scene token.
    pub token: String,
    /// The candidates' poses `(x, y, heading)` in the ego frame, 8 each.
    pub trajectories: Vec<Vec<[f64; 3]>>,
    /// NAVSIM v1 PDMS of each (the heads' target).
    pub pdms: Vec<f64>,
    /// EPDMS (v2, without EC) of each.
    pub epdms: Vec<f64>,
    /// The checkpoint that wrote each (its directory name) and whether it was its greedy plan.
    pub sources: Vec<(String, bool)>,
}

impl CandidateSet {
    /// The indices of the best and the second-best candidate by PDMS (ties: the earlier one).
    pub fn best_two(&self) -> Option<(usize, usize)> {
        let mut order: Vec<usize> = (0..self.pdms.len()).collect();
        order.sort_by(|&a, &b| self.pdms[b].total_cmp(&self.pdms[a]).then(a.cmp(&b)));
        (order.len() >= 2).then(|| (order[0], order[1]))
    }
}

/// The candidate data with its environment tokens.
#[derive(Debug, Clone)]
pub struct CriticData {
    /// The settings it was made with.
    pub config: CriticDataConfig,
    /// The checkpoint whose prefill gave the environment tokens (the actor the critic serves).
    pub actor: String,
    /// The checkpoints that sampled candidates.
    pub sources: Vec<String>,
    /// Observations planned.
    pub planned: usize,
    /// The kept observations.
    pub sets: Vec<CandidateSet>,
    /// Their environment tokens `[N_env, D]`, one per set.
    pub env: Vec<HostTensor>,
}

impl CriticData {
    /// The share of planned observations the filter dropped.
    pub fn dropped_share(&self) -> f64 {
        if self.planned == 0 {
            0.0
        } else {
            1.0 - self.sets.len() as f64 / self.planned as f64
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CandidatesFile {
    format: String,
    version: u32,
    config: CriticDataConfig,
    actor: String,
    sources: Vec<String>,
    planned: usize,
    sets: Vec<CandidateSet>,
}

/// The checkpoints of run `run` that sample candidates: its newest `n` (by step), oldest first.
pub fn source_checkpoints(run: &Path, n: usize) -> Result<Vec<PathBuf>> {
    let root = run.join(CHECKPOINTS_DIR);
    let entries = std::fs::read_dir(&root).map_err(|e| TrainError::io(&root, e))?;
    let mut steps: Vec<(u64, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let step = name.strip_prefix("step-")?.parse::<u64>().ok()?;
            e.path().join(ACTOR_DIR).is_dir().then(|| (step, e.path()))
        })
        .collect();
    steps.sort();
    if steps.is_empty() {
        return Err(TrainError::Input(format!("{}: no checkpoint with an {ACTOR_DIR}/ directory", root.display())));
    }
    let skip = steps.len().saturating_sub(n);
    Ok(steps.into_iter().skip(skip).map(|(_, p)| p).collect())
}

fn dir_name(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// The sampling seed of observation `index` from source checkpoint `source`.
fn stream(seed: u64, source: usize, index: usize) -> u64 {
    let mut z =
        seed ^ (source as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (index as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^ (z >> 31)
}

/// Makes the candidate data of actor run `run` (a run directory with checkpoints) on `src`; `progress` is called
/// with (observations done, total).
pub fn build_critic_data(
    run: &Path,
    src: &SceneSource<'_>,
    codebook: &ActionTokenizer,
    cfg: &CriticDataConfig,
    progress: &dyn Fn(usize, usize),
) -> Result<CriticData> {
    cfg.validate()?;
    let served = resolve_checkpoint(run)?;
    let served_dir = served.join(ACTOR_DIR);
    let tok = load_tokenizer(&served_dir)?
        .ok_or_else(|| TrainError::file(&served_dir, "no tokenizer.json: the actor cannot write its prompt"))?;
    let device = cpu_device();
    let sources = source_checkpoints(run, cfg.checkpoints)?;
    let planners: Vec<Actor> =
        sources.iter().map(|s| Actor::load_dir(&s.join(ACTOR_DIR), &device)).collect::<std::result::Result<_, _>>()?;
    // The served actor is normally the newest source: its prefill then gives the environment tokens too.
    let same = |a: &Path, b: &Path| std::fs::canonicalize(a).ok() == std::fs::canonicalize(b).ok();
    let served_source = sources.iter().position(|s| same(s, &served));
    let separate;
    let actor = match served_source {
        Some(k) => &planners[k],
        None => {
            separate = Actor::load_dir(&served_dir, &device)?;
            &separate
        }
    };
    let samples = build_samples(src, &actor.config, codebook, false, false, cfg.stride, (0.2, 2.0))?;
    let by_token: BTreeMap<&str, &drivestack_scene::Scene> = src.scenes.iter().map(|s| (s.token.as_str(), s)).collect();
    let v2 = Some(V2Options::default());
    let end = codebook.vocabulary().end_id;
    let (mut sets, mut env, mut planned) = (Vec::new(), Vec::new(), 0);
    let started = std::time::Instant::now();
    for (i, sample) in samples.iter().enumerate() {
        progress(i, samples.len());
        if cfg.max_minutes.is_some_and(|m| started.elapsed().as_secs_f64() >= 60.0 * m) {
            break;
        }
        let Some(scene) = by_token.get(sample.token.as_str()) else { continue };
        let Some(map) = src.maps.get(&scene.map_name) else { continue };
        let Ok(cache) = MetricCache::from_scene(scene, map).and_then(|c| PreparedCache::new(&c)) else { continue };
        planned += 1;
        let mut set = CandidateSet {
            token: sample.token.clone(),
            trajectories: Vec::new(),
            pdms: Vec::new(),
            epdms: Vec::new(),
            sources: Vec::new(),
        };
        let mut seen: Vec<Vec<u32>> = Vec::new();
        let mut served_env = None;
        for (k, (planner, source)) in planners.iter().zip(&sources).enumerate() {
            let prefix = planner.prefill(&tok, &sample.obs)?;
            if served_source == Some(k) {
                served_env = prefix.env.clone();
            }
            let greedy = planner.decode_actions(&prefix, ActionDecoding::Greedy)?.tokens;
            let decoding = ActionDecoding::Sample { temperature: cfg.temperature as f32, seed: stream(cfg.seed, k, i) };
            let sampled = if cfg.sampled > 0 {
                planner.decode_candidates(&prefix, 0, cfg.sampled, decoding)?.tokens
            } else {
                vec![]
            };
            for (ids, is_greedy) in greedy.into_iter().map(|t| (t, true)).chain(sampled.into_iter().map(|t| (t, false)))
            {
                let full: Vec<u32> = ids.iter().copied().chain([end]).collect();
                if seen.contains(&full) {
                    continue;
                }
                let Some(plan) = candidate_plan(codebook, &full) else { continue };
                let s = driving_scores(&cache, &plan, v2)?;
                seen.push(full);
                set.trajectories.push(plan);
                set.pdms.push(s.pdms);
                set.epdms.push(s.epdms.unwrap_or(0.0));
                set.sources.push((dir_name(source), is_greedy));
            }
        }
        let (lo, hi) = set.pdms.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        if set.pdms.len() < cfg.min_candidates || hi - lo < cfg.min_gap {
            continue;
        }
        let e = match served_env {
            Some(e) => Some(e),
            None => actor.prefill(&tok, &sample.obs)?.env,
        };
        let e = e.ok_or_else(|| TrainError::Input("the actor's prompt has no camera or BEV tokens".into()))?;
        let [_, n, d] = e.dims();
        env.push(HostTensor::new(vec![n, d], HostTensor::from_tensor(e).data));
        sets.push(set);
    }
    progress(samples.len(), samples.len());
    Ok(CriticData {
        config: cfg.clone(),
        actor: dir_name(&served),
        sources: sources.iter().map(|s| dir_name(s)).collect(),
        planned,
        sets,
        env,
    })
}

impl CriticData {
    /// Writes the data into `dir` (created if needed): the tensors, then the description.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        let json = dir.join(CANDIDATES_JSON);
        if json.exists() {
            std::fs::remove_file(&json).map_err(|e| TrainError::io(&json, e))?;
        }
        let tensors: BTreeMap<String, HostTensor> =
            self.env.iter().enumerate().map(|(i, t)| (format!("env.{i}"), t.clone())).collect();
        write_safetensors(&dir.join(ENV_TENSORS), &tensors, StoreDtype::F32)?;
        write_json(
            &json,
            &CandidatesFile {
                format: CRITIC_DATA_FORMAT.into(),
                version: CRITIC_DATA_VERSION,
                config: self.config.clone(),
                actor: self.actor.clone(),
                sources: self.sources.clone(),
                planned: self.planned,
                sets: self.sets.clone(),
            },
        )
    }

    /// Whether `dir` holds complete candidate data.
    pub fn exists(dir: &Path) -> bool {
        dir.join(CANDIDATES_JSON).is_file()
    }

    /// Reads what [`CriticData::save`] wrote; a foreign, future or inconsistent file is an error naming it.
    pub fn load(dir: &Path) -> Result<CriticData> {
        let json = dir.join(CANDIDATES_JSON);
        let text = std::fs::read_to_string(&json).map_err(|e| TrainError::io(&json, e))?;
        let head: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| TrainError::file(&json, format!("invalid JSON: {e}")))?;
        if head.get("format").and_then(|f| f.as_str()) != Some(CRITIC_DATA_FORMAT) {
            return Err(TrainError::file(&json, format!("format: expected `{CRITIC_DATA_FORMAT}`")));
        }
        if head.get("version").and_then(|v| v.as_u64()) != Some(u64::from(CRITIC_DATA_VERSION)) {
            return Err(TrainError::file(&json, format!("version: expected {CRITIC_DATA_VERSION} (this build's)")));
        }
        let f: CandidatesFile = serde_json::from_value(head).map_err(|e| TrainError::file(&json, e.to_string()))?;
        let path = dir.join(ENV_TENSORS);
        let mut stored = read_safetensors(&path)?;
        let mut env = Vec::with_capacity(f.sets.len());
        for (i, set) in f.sets.iter().enumerate() {
            let t = stored
                .remove(&format!("env.{i}"))
                .ok_or_else(|| TrainError::file(&path, format!("tensor `env.{i}` is missing")))?;
            let n = set.trajectories.len();
            if t.shape.len() != 2 || n != set.pdms.len() || n != set.epdms.len() || n != set.sources.len() {
                return Err(TrainError::file(&json, format!("observation {i} ({}): inconsistent lengths", set.token)));
            }
            env.push(t);
        }
        Ok(CriticData { config: f.config, actor: f.actor, sources: f.sources, planned: f.planned, sets: f.sets, env })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::CODEBOOK_DIR;
    use crate::test_support::world;

    #[test]
    fn candidates_are_scored_filtered_stored_and_read_back() {
        let (scenes, maps) = world();
        let tmp = tempfile::tempdir().expect("temp dir");
        let run = tmp.path().join("s1");
        crate::test_support::stage1_run(&run, &scenes, &maps, 3);
        let src = SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5), images: None };
        let codebook = ActionTokenizer::load(run.join(CODEBOOK_DIR)).expect("codebook");
        assert_eq!(source_checkpoints(&run, 2).expect("lists").len(), 2);

        let loose = CriticDataConfig { min_candidates: 2, min_gap: 0.0, stride: 1, ..CriticDataConfig::default() };
        let all = build_critic_data(&run, &src, &codebook, &loose, &|_, _| ()).expect("builds");
        assert_eq!(all.sources.len(), 3);
        assert!(
            all.planned > 0 && !all.sets.is_empty() && all.sets.len() <= all.planned,
            "{} of {}",
            all.sets.len(),
            all.planned
        );
        let served = resolve_checkpoint(&run).expect("newest").join(ACTOR_DIR);
        let d = Actor::load_dir(&served, &cpu_device()).expect("loads").config.vlm.text.hidden_size;
        for (set, env) in all.sets.iter().zip(&all.env) {
            assert!(set.trajectories.len() >= 2 && set.trajectories.len() <= 9, "{set:?}");
            assert!(set.trajectories.iter().all(|t| t.len() == 8));
            assert!(set.pdms.iter().chain(&set.epdms).all(|p| (0.0..=1.0).contains(p)));
            assert_eq!(env.shape[1], d);
            // Every source's greedy plan is a candidate unless another source wrote the same tokens first.
            assert!(set.sources.iter().any(|(_, greedy)| *greedy));
        }
        // A stricter gap keeps a subset, each with the gap.
        let strict = CriticDataConfig { min_gap: 0.3, ..loose.clone() };
        let kept = build_critic_data(&run, &src, &codebook, &strict, &|_, _| ()).expect("builds");
        assert!(kept.sets.len() <= all.sets.len());
        for set in &kept.sets {
            let (lo, hi) = set.pdms.iter().fold((1.0f64, 0.0f64), |(lo, hi), &p| (lo.min(p), hi.max(p)));
            assert!(hi - lo >= 0.3, "{set:?}");
        }
        // Round trip, then a future version is refused by file and field.
        let dir = tmp.path().join("data");
        all.save(&dir).expect("saves");
        let back = CriticData::load(&dir).expect("loads");
        assert_eq!(back.sets, all.sets);
        assert_eq!(back.env, all.env);
        assert_eq!(back.planned, all.planned);
        let json = dir.join(CANDIDATES_JSON);
        let text = std::fs::read_to_string(&json).expect("reads");
        std::fs::write(&json, text.replace("\"version\": 1", "\"version\": 2")).expect("writes");
        let err = CriticData::load(&dir).expect_err("future version").to_string();
        assert!(err.contains(CANDIDATES_JSON) && err.contains("version"), "{err}");
    }

    #[test]
    fn the_best_two_are_ordered_by_pdms() {
        let set = CandidateSet {
            token: "t".into(),
            trajectories: vec![vec![]; 4],
            pdms: vec![0.4, 0.9, 0.9, 0.1],
            epdms: vec![0.0; 4],
            sources: vec![("a".into(), true); 4],
        };
        assert_eq!(set.best_two(), Some((1, 2)));
        assert!(CriticDataConfig { min_gap: 1.5, ..CriticDataConfig::default() }.validate().is_err());
    }
}
