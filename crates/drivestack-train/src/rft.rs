//! Stage 2: reinforcement fine-tuning with GRPO (paper §3.4, supplementary "Details of Reinforcement
//! Fine-Tuning"), resumable, starting from a stage-1 checkpoint.
//!
//! Each optimiser step draws `batch` training observations (a seeded shuffle, epoch after epoch) and splits them
//! over data-parallel threads that each own a replica of the policy. Per observation:
//!
//! 1. the current policy π_old (the replica's weights, without autodiff) prefills the prompt once and samples
//!    the group of K candidates from that one prefix (its KV cache forked into K rows), unconstrained by
//!    default, recording each token's log-probability under the sampling distribution (temperature, masking);
//! 2. each candidate is decoded and scored alone against the scene's metric cache, built once at the start
//!    ([`crate::grpo::group_rewards`]): `r = r_driving + α_fmt·r_fmt`;
//! 3. the frozen reference π_ref (the stage-1 checkpoint) and the trained policy π_θ compute the candidates'
//!    sequence log-likelihoods on the same distribution in one teacher-forced pass each
//!    ([`Actor::sequence_logprobs`]); π_θ's carries the gradient;
//! 4. the group-relative advantages, the clipped sequence-level surrogate and the k3 KL make the loss
//!    ([`crate::grpo::grpo_loss`]), averaged over the batch's groups.
//!
//! The gradients of the threads are summed and one AdamW step is taken at the schedule's learning rate. With one
//! update per sampled batch (as here) π_θ = π_old when the loss is taken, so the ratio is 1 up to rounding and
//! the clip fraction 0: the surrogate's gradient is the advantage-weighted score function. The run lives in a
//! [`RunDir`] like stage 1's: a re-run resumes from the newest checkpoint and writes the curve an uninterrupted
//! run writes (the sampling streams are seeded by step and observation).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use drivestack_model::actor::checkpoint::load_tokenizer;
use drivestack_model::actor::{ActionDecoding, Actor};
use drivestack_model::burn::module::Module;
use drivestack_model::burn::optim::{GradientsAccumulator, GradientsParams, ModuleOptimizer};
use drivestack_model::burn::tensor::Device;
use drivestack_model::cpu_device;
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_pdm::{MetricCache, PreparedCache};
use drivestack_tokenizer::ActionTokenizer;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{Budget, RftConfig, RftTrainable};
use crate::error::{Result, TrainError};
use crate::eval::{codebook_dir, resolve_checkpoint};
use crate::grpo::{group_advantages, group_rewards, grpo_loss, CandidateReward};
use crate::run::{
    read_json, read_weights, write_json, write_weights, RunDir, ACTOR_DIR, CHECKPOINT_FORMAT_VERSION, CODEBOOK_DIR,
};
use crate::sample::{build_samples, Sample, SceneSource};
use crate::sft::{balanced_chunks, grad_norm, optimizer, run_workers};

/// The data of a stage-2 run.
pub struct RftData<'a> {
    /// Training scenes (observations and, through their metric caches, the reward).
    pub train: SceneSource<'a>,
    /// What identifies the data (dataset path and manifest checksum): a resume on other data is refused.
    pub identity: String,
}

/// Mean and population standard deviation of a quantity over a step's candidates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

impl Stat {
    /// The statistics of `values` (`None` when empty).
    pub fn of(values: &[f64]) -> Option<Stat> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Some(Stat { mean, std: var.sqrt() })
    }
}

/// One line of a stage-2 `metrics.jsonl`. The sub-scores are NAVSIM v1's over the candidates that decode
/// (`None` when none did); the reward, driving and format terms are over every candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RftMetrics {
    /// Optimiser steps done.
    pub step: u64,
    /// The learning rate of this step.
    pub lr: f64,
    /// The loss `β·KL − surrogate`, the batch mean.
    pub loss: f64,
    /// The reward `r_driving + α_fmt·r_fmt`.
    pub reward: Stat,
    /// r_driving (0 for a candidate that does not decode).
    pub driving: Stat,
    /// r_fmt with the configured terms.
    pub format: Stat,
    /// NC of the decodable candidates.
    pub nc: Option<Stat>,
    /// TTC.
    pub ttc: Option<Stat>,
    /// DAC.
    pub dac: Option<Stat>,
    /// EP (v1, against the scene's PDM-Closed reference).
    pub ep: Option<Stat>,
    /// Comfort (v1).
    pub c: Option<Stat>,
    /// PDMS (v1).
    pub pdms: Option<Stat>,
    /// Share of the groups whose advantages are all zero (their candidates were rewarded alike).
    pub zero_advantage_share: f64,
    /// Mean k3 KL to the reference.
    pub kl: f64,
    /// Mean clipped surrogate.
    pub surrogate: f64,
    /// Share of the candidates whose ratio left `[1 − ε_c, 1 + ε_c]`.
    pub clip_fraction: f64,
    /// Mean sequence log-probability of the sampled candidates under the sampling policy.
    pub logprob: f64,
    /// Share of the candidates that do not decode.
    pub invalid_share: f64,
    /// Mean number of sampled tokens per candidate.
    pub tokens: f64,
    /// The global L2 norm of the batch gradient before clipping.
    pub grad_norm: f64,
    /// Observations per second of this step.
    pub observations_per_s: f64,
    /// Optimisation wall time of the run so far, over all resumes (s).
    pub wall_s: f64,
}

/// What a run reports when it stops.
#[derive(Debug, Clone)]
pub struct RftOutcome {
    /// Steps done (over all resumes).
    pub steps: u64,
    /// The step it resumed from (0: a fresh run).
    pub resumed_from: u64,
    /// The last step's metrics.
    pub last: Option<RftMetrics>,
    /// The newest checkpoint.
    pub checkpoint: Option<PathBuf>,
    /// Whether it stopped early on request ([`RftHooks::stop_after`]).
    pub interrupted: bool,
    /// Training observations (scenes with a full expert future and a metric cache).
    pub observations: usize,
}

/// What is called after every step: its metrics and the spent fraction of the budget.
pub type RftStepCallback<'a> = dyn Fn(&RftMetrics, f64) + 'a;

/// Callbacks and test hooks.
#[derive(Default)]
pub struct RftHooks<'a> {
    /// Called after every step with its metrics and the spent fraction of the budget.
    pub on_step: Option<&'a RftStepCallback<'a>>,
    /// Called with status lines (set-up, checkpoints).
    pub on_status: Option<&'a dyn Fn(&str)>,
    /// Stops right after this step, writing nothing more, as a kill would (tests).
    pub stop_after: Option<u64>,
}

/// `state.json` of a stage-2 checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RftState {
    format_version: u64,
    step: u64,
    epoch: u64,
    /// Observation indices left in the current epoch (drawn from the end).
    order: Vec<usize>,
    /// The order RNG's word position (decimal, u128).
    rng_word_pos: String,
    /// Optimisation wall time so far (s).
    spent_s: f64,
    /// Observations drawn so far.
    observations_seen: u64,
}

/// The resolved configuration file: the settings, the stage-1 checkpoint and the data.
#[derive(Serialize)]
struct Resolved<'a> {
    data_identity: &'a str,
    init: String,
    #[serde(flatten)]
    config: &'a RftConfig,
}

/// Freezes what `trainable` leaves out: with [`RftTrainable::Decoder`] the vision tower (with its mergers), the BEV
/// encoder and its projections and the ego embedding.
fn apply_trainable(mut actor: Actor, trainable: RftTrainable) -> Actor {
    if trainable == RftTrainable::Decoder {
        actor.vlm.visual = actor.vlm.visual.no_grad();
        actor.bev = actor.bev.take().map(Module::no_grad);
        actor.bev_merger = actor.bev_merger.take().map(Module::no_grad);
        actor.bev_deepstack = std::mem::take(&mut actor.bev_deepstack).into_iter().map(Module::no_grad).collect();
        actor.ego_embed = actor.ego_embed.take().map(Module::no_grad);
    }
    actor
}

/// A training observation and its scene's prepared metric cache.
struct Observation {
    sample: Sample,
    cache: PreparedCache,
}

/// What every worker of a step shares.
struct StepContext<'a> {
    cfg: &'a RftConfig,
    tok: &'a TextTokenizer,
    codebook: &'a ActionTokenizer,
    observations: &'a [Observation],
    /// Observations in the whole batch.
    total: usize,
    step: u64,
}

/// What one observation's group gave.
struct GroupOut {
    rewards: Vec<CandidateReward>,
    /// Sequence log-probabilities under the sampling policy.
    old: Vec<f64>,
    tokens: Vec<usize>,
    zero_advantage: bool,
    kl: f64,
    surrogate: f64,
    clip_fraction: f64,
}

struct WorkerOut {
    groups: Vec<GroupOut>,
    grads: GradientsParams,
}

/// The sampling seed of observation `index` at step `step`: a resumed run draws what the uninterrupted one drew.
fn sampling_seed(seed: u64, step: u64, index: usize) -> u64 {
    let mut z = seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (index as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The host values of a `[n]` tensor as f64.
fn host(t: drivestack_model::burn::tensor::Tensor<1>) -> Result<Vec<f64>> {
    let v = t.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| TrainError::Input(format!("{e:?}")))?;
    Ok(v.into_iter().map(f64::from).collect())
}

/// Samples, scores and differentiates the groups of `members` (indices into the observations) on `policy`
/// (autodiff) against `reference`; the gradient of each group's loss is weighted by `1 / total`.
fn worker_step(policy: &Actor, reference: &Actor, cx: &StepContext<'_>, members: &[usize]) -> Result<WorkerOut> {
    let cfg = cx.cfg;
    let sampler = policy.valid();
    let temperature = cfg.temperature as f32;
    let end = cx.codebook.vocabulary().end_id;
    let mut acc = GradientsAccumulator::new();
    let mut groups = Vec::with_capacity(members.len());
    for &i in members {
        let o = &cx.observations[i];
        let obs = &o.sample.obs;
        // 1. K candidates from one prefill of π_old.
        let prefix = sampler.prefill(cx.tok, obs)?;
        let decoding = ActionDecoding::Sample { temperature, seed: sampling_seed(cfg.seed, cx.step, i) };
        let gen = sampler.decode_candidates_with(&prefix, 0, cfg.group, decoding, cfg.grammar)?;
        let old: Vec<f64> = gen.logprobs.iter().map(|l| l.iter().map(|&x| f64::from(x)).sum()).collect();
        // 2. Each candidate scored alone (the grammar-masked sampler writes no end token: it is implied).
        let generated: Vec<Vec<u32>> = if cfg.grammar {
            gen.tokens.iter().map(|t| t.iter().copied().chain([end]).collect()).collect()
        } else {
            gen.tokens.clone()
        };
        let rewards = group_rewards(&cfg.reward, cx.codebook, &o.cache, &generated)?;
        let totals: Vec<f64> = rewards.iter().map(|r| r.total).collect();
        let advantages = group_advantages(&totals, cfg.advantage_eps);
        // 3. π_ref and π_θ on the sampled tokens, same distribution.
        let ref_prefix = reference.prefill(cx.tok, obs)?;
        let reference_lp = host(reference.sequence_logprobs(&ref_prefix, 0, &gen.tokens, temperature, cfg.grammar)?)?;
        let policy_prefix = policy.prefill(cx.tok, obs)?;
        let logp = policy.sequence_logprobs(&policy_prefix, 0, &gen.tokens, temperature, cfg.grammar)?;
        // 4. The group's loss, its share of the batch mean.
        let g = grpo_loss(logp, &old, &reference_lp, &advantages, cfg.clip_range, cfg.kl_beta)?;
        let loss = g.loss.div_scalar(cx.total as f32);
        acc.accumulate(policy, GradientsParams::from_grads(loss.sum().backward(), policy));
        groups.push(GroupOut {
            zero_advantage: advantages.iter().all(|&a| a == 0.0),
            tokens: gen.tokens.iter().map(Vec::len).collect(),
            rewards,
            old,
            kl: g.kl,
            surrogate: g.surrogate,
            clip_fraction: g.clip_fraction,
        });
    }
    Ok(WorkerOut { groups, grads: acc.grads() })
}

/// The metrics of a step's groups (`lr`, gradient norm and timing filled in by the caller).
fn step_metrics(groups: &[GroupOut], beta: f64) -> RftMetrics {
    let all: Vec<&CandidateReward> = groups.iter().flat_map(|g| &g.rewards).collect();
    let n = all.len().max(1) as f64;
    let field = |f: &dyn Fn(&CandidateReward) -> f64| -> Vec<f64> { all.iter().map(|r| f(r)).collect() };
    let scored = |f: &dyn Fn(&crate::grpo::DrivingScores) -> f64| -> Option<Stat> {
        Stat::of(&all.iter().filter_map(|r| r.scores.as_ref().map(f)).collect::<Vec<_>>())
    };
    let zero = Stat { mean: 0.0, std: 0.0 };
    let k = |f: &dyn Fn(&GroupOut) -> f64| groups.iter().map(f).sum::<f64>() / groups.len().max(1) as f64;
    let (kl, surrogate) = (k(&|g| g.kl), k(&|g| g.surrogate));
    RftMetrics {
        step: 0,
        lr: 0.0,
        loss: beta * kl - surrogate,
        reward: Stat::of(&field(&|r| r.total)).unwrap_or(zero),
        driving: Stat::of(&field(&|r| r.driving)).unwrap_or(zero),
        format: Stat::of(&field(&|r| r.format)).unwrap_or(zero),
        nc: scored(&|s| s.nc),
        ttc: scored(&|s| s.ttc),
        dac: scored(&|s| s.dac),
        ep: scored(&|s| s.ep),
        c: scored(&|s| s.c),
        pdms: scored(&|s| s.pdms),
        zero_advantage_share: groups.iter().filter(|g| g.zero_advantage).count() as f64 / groups.len().max(1) as f64,
        kl,
        surrogate,
        clip_fraction: k(&|g| g.clip_fraction),
        logprob: groups.iter().flat_map(|g| &g.old).sum::<f64>() / n,
        invalid_share: all.iter().filter(|r| !r.valid).count() as f64 / n,
        tokens: groups.iter().flat_map(|g| &g.tokens).sum::<usize>() as f64 / n,
        grad_norm: 0.0,
        observations_per_s: 0.0,
        wall_s: 0.0,
    }
}

const ORDER_SALT: u64 = 0x5246_5400;

/// The state of a stage-2 optimisation.
struct Trainer<'c> {
    cfg: &'c RftConfig,
    tok: TextTokenizer,
    codebook: ActionTokenizer,
    observations: Vec<Observation>,
    workers: usize,
    device: Device,
    policy: Actor,
    reference: Actor,
    optim: ModuleOptimizer,
    rng: ChaCha8Rng,
    state: RftState,
}

impl<'c> Trainer<'c> {
    /// Loads the policy and the frozen reference from stage-1 checkpoint `ck`, renders the observations and
    /// builds their metric caches.
    fn new(
        cfg: &'c RftConfig,
        data: &RftData<'_>,
        ck: &Path,
        codebook: ActionTokenizer,
        say: &dyn Fn(&str),
    ) -> Result<Self> {
        let actor_dir = ck.join(ACTOR_DIR);
        let tok = load_tokenizer(&actor_dir)?
            .ok_or_else(|| TrainError::file(&actor_dir, "no tokenizer.json: the actor cannot write its prompt"))?;
        let device: Device = cpu_device().autodiff();
        let policy = apply_trainable(Actor::load_dir(&actor_dir, &device)?, cfg.trainable);
        let reference = Actor::load_dir(&actor_dir, &cpu_device())?.no_grad();
        if policy.config.vocab.end_id != codebook.vocabulary().end_id {
            return Err(TrainError::file(&actor_dir, "the actor's action vocabulary differs from its run's codebook"));
        }
        let samples = build_samples(&data.train, &policy.config, &codebook, false, false, cfg.data.stride, (0.2, 2.0))?;
        let by_token: BTreeMap<&str, &drivestack_scene::Scene> =
            data.train.scenes.iter().map(|s| (s.token.as_str(), s)).collect();
        use rayon::prelude::*;
        let caches: Vec<Option<PreparedCache>> = samples
            .par_iter()
            .map(|s| {
                let scene = by_token.get(s.token.as_str())?;
                let map = data.train.maps.get(&scene.map_name)?;
                let cache = MetricCache::from_scene(scene, map).ok()?;
                PreparedCache::new(&cache).ok()
            })
            .collect();
        let total = samples.len();
        let observations: Vec<Observation> = samples
            .into_iter()
            .zip(caches)
            .filter_map(|(sample, cache)| cache.map(|cache| Observation { sample, cache }))
            .collect();
        if observations.is_empty() {
            return Err(TrainError::Input(format!(
                "split `{}` has no scene with a full expert future and a metric cache to sample observations from",
                cfg.data.split
            )));
        }
        say(&format!(
            "{} training observations with metric caches ({} without a cache skipped); K = {}, {} sampling at T = {}",
            observations.len(),
            total - observations.len(),
            cfg.group,
            if cfg.grammar { "grammar-masked" } else { "unconstrained" },
            cfg.temperature
        ));
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let workers = if cfg.workers == 0 { cores } else { cfg.workers }.clamp(1, cfg.batch);
        Ok(Trainer {
            cfg,
            tok,
            codebook,
            observations,
            workers,
            device,
            policy,
            reference,
            optim: optimizer(&cfg.optim),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ ORDER_SALT),
            state: RftState {
                format_version: CHECKPOINT_FORMAT_VERSION,
                step: 0,
                epoch: 0,
                order: Vec::new(),
                rng_word_pos: "0".into(),
                spent_s: 0.0,
                observations_seen: 0,
            },
        })
    }

    fn resume(&mut self, ck: &Path) -> Result<()> {
        let st: RftState = read_json(&ck.join("state.json"))?;
        if st.order.iter().any(|&i| i >= self.observations.len()) {
            return Err(TrainError::file(ck.join("state.json"), "observation indices beyond the training set"));
        }
        let (loaded, optim) = read_weights(ck, self.policy.clone(), optimizer(&self.cfg.optim))?;
        self.policy = apply_trainable(loaded, self.cfg.trainable);
        self.optim = optim;
        let pos: u128 = st
            .rng_word_pos
            .parse()
            .map_err(|_| TrainError::file(ck.join("state.json"), "rng_word_pos is not a number"))?;
        self.rng.set_word_pos(pos);
        self.state = st;
        Ok(())
    }

    fn write_checkpoint(&self, dir: &Path) -> Result<()> {
        write_weights(dir, &self.policy, &self.tok, &self.optim)?;
        let mut st = self.state.clone();
        st.rng_word_pos = self.rng.get_word_pos().to_string();
        write_json(&dir.join("state.json"), &st)
    }

    fn progress(&self) -> f64 {
        let st = &self.state;
        match self.cfg.budget {
            Budget::Steps(n) => st.step as f64 / n as f64,
            Budget::Minutes(m) => st.spent_s / (m * 60.0),
            Budget::Epochs(e) => st.observations_seen as f64 / (e * self.observations.len() as f64),
        }
    }

    fn draw(&mut self) -> Vec<usize> {
        let mut picked = Vec::with_capacity(self.cfg.batch);
        for _ in 0..self.cfg.batch {
            if self.state.order.is_empty() {
                let mut order: Vec<usize> = (0..self.observations.len()).collect();
                order.shuffle(&mut self.rng);
                self.state.order = order;
                self.state.epoch += 1;
            }
            if let Some(i) = self.state.order.pop() {
                picked.push(i);
            }
        }
        picked
    }

    /// One optimiser step at learning rate `lr`: the step's metrics (timing left to the caller).
    fn step(&mut self, lr: f64) -> Result<RftMetrics> {
        let picked = self.draw();
        let chunks = balanced_chunks(&picked, self.workers);
        let cx = StepContext {
            cfg: self.cfg,
            tok: &self.tok,
            codebook: &self.codebook,
            observations: &self.observations,
            total: picked.len(),
            step: self.state.step,
        };
        let (policy, reference, device) = (&self.policy, &self.reference, &self.device);
        let replicas: Vec<(Actor, Actor, &[usize])> =
            chunks.iter().map(|chunk| (policy.clone().fork(device), reference.clone(), *chunk)).collect();
        let cx = &cx;
        let results = run_workers(replicas, |(replica, reference, chunk)| worker_step(&replica, &reference, cx, chunk));
        let mut acc = GradientsAccumulator::new();
        let mut groups = Vec::with_capacity(picked.len());
        for r in results {
            let r = r?;
            groups.extend(r.groups);
            acc.accumulate(&self.policy, r.grads);
        }
        let grads = acc.grads();
        let mut m = step_metrics(&groups, self.cfg.kl_beta);
        m.grad_norm = grad_norm(&self.policy, &grads);
        m.lr = lr;
        self.policy = self.optim.step(lr, self.policy.clone(), grads);
        self.state.step += 1;
        self.state.observations_seen += picked.len() as u64;
        m.step = self.state.step;
        Ok(m)
    }
}

/// The run's codebook: the one already in the run directory, else the stage-1 run's, copied there.
fn run_codebook(run: &RunDir, init_checkpoint: &Path) -> Result<ActionTokenizer> {
    let dir = run.path().join(CODEBOOK_DIR);
    let cb_err = |d: &Path, e: drivestack_tokenizer::CodebookError| TrainError::file(d, e.to_string());
    if !dir.is_dir() {
        let src = codebook_dir(init_checkpoint)?;
        let stored = drivestack_tokenizer::load(&src).map_err(|e| cb_err(&src, e))?;
        drivestack_tokenizer::save(&dir, &stored).map_err(|e| cb_err(&dir, e))?;
    }
    ActionTokenizer::load(&dir).map_err(|e| cb_err(&dir, e))
}

/// Trains stage 2 into `out` (creating or resuming the run there) from `init`, a stage-1 run directory (its
/// newest checkpoint) or checkpoint directory, which is also the frozen reference.
pub fn train_rft(
    out: &Path,
    init: &Path,
    cfg: &RftConfig,
    data: &RftData<'_>,
    hooks: &RftHooks<'_>,
) -> Result<RftOutcome> {
    cfg.validate()?;
    let say = |m: &str| {
        tracing::info!("{m}");
        if let Some(f) = hooks.on_status {
            f(m);
        }
    };
    let init_ck = resolve_checkpoint(init)?;
    let init_name = std::fs::canonicalize(&init_ck).unwrap_or_else(|_| init_ck.clone()).display().to_string();
    let run = RunDir::open(out)?;
    let resolved = toml::to_string(&Resolved { data_identity: &data.identity, init: init_name, config: cfg })
        .map_err(|e| TrainError::Input(format!("the configuration does not serialise: {e}")))?;
    run.write_or_check_config(&resolved)?;
    let codebook = run_codebook(&run, &init_ck)?;
    say(&format!("policy and frozen reference from {}", init_ck.display()));
    let mut t = Trainer::new(cfg, data, &init_ck, codebook, &say)?;
    let mut checkpoint = run.latest()?;
    if let Some(ck) = &checkpoint {
        t.resume(ck)?;
        say(&format!("resuming from {} (step {})", ck.display(), t.state.step));
    }
    let resumed_from = t.state.step;
    let mut metrics = run.metrics_from(t.state.step)?;
    let save = |t: &Trainer<'_>| -> Result<PathBuf> {
        run.write_checkpoint(t.state.step, cfg.checkpoint.keep_last, cfg.checkpoint.keep_every, |dir| {
            t.write_checkpoint(dir)
        })
    };
    let mut last = None;
    let observations = t.observations.len();
    while t.progress() < 1.0 {
        let t0 = Instant::now();
        let lr = cfg.schedule.at(t.progress());
        let mut m = t.step(lr)?;
        // The budget counts optimisation steps only: set-up and checkpoints are not in it.
        t.state.spent_s += t0.elapsed().as_secs_f64();
        m.observations_per_s = cfg.batch as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        m.wall_s = t.state.spent_s;
        metrics.append(&m)?;
        if let Some(f) = hooks.on_step {
            f(&m, t.progress());
        }
        last = Some(m);
        if hooks.stop_after == Some(t.state.step) {
            return Ok(RftOutcome {
                steps: t.state.step,
                resumed_from,
                last,
                checkpoint,
                interrupted: true,
                observations,
            });
        }
        if t.state.step.is_multiple_of(cfg.checkpoint.every_steps) {
            checkpoint = Some(save(&t)?);
            say(&format!("checkpoint at step {}", t.state.step));
        }
    }
    let name = crate::run::checkpoint_name(t.state.step);
    if checkpoint.as_ref().and_then(|c| c.file_name()).is_none_or(|n| n.to_string_lossy() != name) {
        checkpoint = Some(save(&t)?);
    }
    Ok(RftOutcome { steps: t.state.step, resumed_from, last, checkpoint, interrupted: false, observations })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SftConfig;
    use crate::sft::{train_sft, SftData, SftHooks};
    use crate::test_support::world;
    use drivestack_model::actor::ActorRequest;
    use drivestack_model::burn::tensor::activation::log_softmax;
    use drivestack_tokenizer::grammar::{Allowed, Grammar};

    /// A 2-step tiny stage-1 run on `scenes` in `dir` (its newest checkpoint is the stage-2 start).
    fn stage1(dir: &Path, scenes: &[drivestack_scene::Scene], maps: &BTreeMap<String, drivestack_scene::Map>) {
        let mut c = SftConfig::for_preset("tiny");
        c.batch = 2;
        c.workers = 1;
        c.budget = Budget::Steps(2);
        c.codebook.scales = 4;
        c.codebook.codes = 8;
        c.data.val_split = None;
        let data = SftData {
            train: SceneSource { scenes, maps, world_seed: Some(5), images: None },
            val: None,
            identity: "test world".into(),
            codebook: None,
        };
        train_sft(dir, &c, &data, &SftHooks::default()).expect("stage 1 trains");
    }

    fn tiny_rft(steps: u64) -> RftConfig {
        let mut c = RftConfig::for_preset("tiny");
        c.batch = 2;
        c.group = 3;
        c.workers = 1;
        c.budget = Budget::Steps(steps);
        c.checkpoint.every_steps = 2;
        // A large step so that the policy visibly moves in a few steps.
        c.schedule = crate::schedule::Schedule { lr: 1e-2, warmup_ratio: 0.0, final_ratio: 1.0 };
        c
    }

    fn lines(dir: &Path) -> Vec<RftMetrics> {
        std::fs::read_to_string(dir.join(crate::run::METRICS_FILE))
            .expect("metrics")
            .lines()
            .map(|l| serde_json::from_str(l).expect("a metrics line"))
            .collect()
    }

    #[test]
    fn the_ratio_log_probs_equal_a_teacher_forced_pass_on_the_sampled_tokens() {
        let (scenes, maps) = world();
        let tmp = tempfile::tempdir().expect("temp dir");
        let s1 = tmp.path().join("s1");
        stage1(&s1, &scenes, &maps);
        let ck = resolve_checkpoint(&s1).expect("a checkpoint");
        let dir = ck.join(ACTOR_DIR);
        let tok = load_tokenizer(&dir).expect("reads").expect("a tokenizer");
        let policy =
            apply_trainable(Actor::load_dir(&dir, &cpu_device().autodiff()).expect("loads"), RftTrainable::Decoder);
        let codebook = ActionTokenizer::load(s1.join(CODEBOOK_DIR)).expect("codebook");
        let src = SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5), images: None };
        let samples = build_samples(&src, &policy.config, &codebook, false, false, 1, (0.2, 2.0)).expect("samples");
        let obs = &samples[0].obs;
        let sampler = policy.valid();
        let prefix = sampler.prefill(&tok, obs).expect("prefill");
        for (grammar, temperature) in [(false, 1.0f32), (false, 0.7), (true, 1.0), (true, 1.3)] {
            let decoding = ActionDecoding::Sample { temperature, seed: 11 };
            let gen = sampler.decode_candidates_with(&prefix, 0, 5, decoding, grammar).expect("samples");
            let lengths: Vec<usize> = gen.tokens.iter().map(Vec::len).collect();
            let sampled: Vec<f64> = gen.logprobs.iter().map(|l| l.iter().map(|&x| f64::from(x)).sum()).collect();
            // A backward pass consumes the graph: each one gets its own prefill.
            let grad_prefix = policy.prefill(&tok, obs).expect("prefill with autodiff");
            let lp =
                policy.sequence_logprobs(&grad_prefix, 0, &gen.tokens, temperature, grammar).expect("teacher-forced");
            let forced = host(lp.clone()).expect("host");
            for (k, (a, b)) in sampled.iter().zip(&forced).enumerate() {
                assert!(
                    (a - b).abs() < 1e-5,
                    "grammar {grammar}, T {temperature}: candidate {k} ({} tokens): sampled {a}, teacher-forced {b}",
                    lengths[k]
                );
            }
            if grammar {
                // The grammar-masked tails against a cache-free forward pass of the whole prompt and tail.
                let g = Grammar::new(policy.config.vocab);
                for (k, t) in gen.tokens.iter().enumerate() {
                    let req = ActorRequest { targets: Some(t.clone()), action_logits: true, ..Default::default() };
                    let logits = sampler.forward(&tok, obs, &req).expect("forward").action_logits.expect("logits");
                    let mut sum = 0.0f64;
                    for (step, &id) in t.iter().enumerate() {
                        let Some(Allowed::Scales(r) | Allowed::Codes(r)) = g.allowed_at(step) else {
                            panic!("step {step}")
                        };
                        let row = logits.clone().narrow(1, step, 1).narrow(2, r.start as usize, r.len());
                        let lp = log_softmax(row.div_scalar(temperature), 2);
                        let v = lp.into_data().try_to_vec::<f32>().expect("f32");
                        sum += f64::from(v[(id - r.start) as usize]);
                    }
                    assert!(
                        (sum - forced[k]).abs() < 1e-5,
                        "candidate {k}: full pass {sum}, cached pass {}",
                        forced[k]
                    );
                }
            } else {
                assert!(lengths.iter().all(|&l| (1..=17).contains(&l)), "{lengths:?}");
            }
            // The gradient reaches the decoder and not the frozen projectors.
            let grads = GradientsParams::from_grads(lp.sum().backward(), &policy);
            assert!(grad_norm(&policy, &grads) > 0.0);
            let again = policy.prefill(&tok, obs).expect("prefill with autodiff");
            let lp = policy.sequence_logprobs(&again, 0, &gen.tokens, temperature, grammar).expect("again");
            let frozen = GradientsParams::from_grads(lp.sum().backward(), &policy.vlm.visual);
            assert!(frozen.is_empty(), "the vision tower and its mergers are frozen in stage 2");
        }
    }

    #[test]
    fn a_killed_rft_run_resumes_onto_the_uninterrupted_curve() {
        let (scenes, maps) = world();
        let tmp = tempfile::tempdir().expect("temp dir");
        let s1 = tmp.path().join("s1");
        stage1(&s1, &scenes, &maps);
        let data = RftData {
            train: SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5), images: None },
            identity: "test world".into(),
        };
        let cfg = tiny_rft(5);
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let whole = train_rft(&a, &s1, &cfg, &data, &RftHooks::default()).expect("trains");
        assert_eq!((whole.steps, whole.interrupted), (5, false));
        assert!(a.join(CODEBOOK_DIR).is_dir(), "the stage-1 codebook is copied into the run");
        let hooks = RftHooks { stop_after: Some(3), ..Default::default() };
        let cut = train_rft(&b, &s1, &cfg, &data, &hooks).expect("trains until the kill");
        assert!(cut.interrupted);
        let resumed = train_rft(&b, &s1, &cfg, &data, &RftHooks::default()).expect("resumes");
        assert_eq!((resumed.resumed_from, resumed.steps), (2, 5));
        let timeless = |m: Vec<RftMetrics>| -> Vec<RftMetrics> {
            m.into_iter().map(|m| RftMetrics { observations_per_s: 0.0, wall_s: 0.0, ..m }).collect()
        };
        let (ma, mb) = (lines(&a), lines(&b));
        assert_eq!(ma.len(), 5);
        assert_eq!(timeless(ma.clone()), timeless(mb), "the resumed curve differs from the uninterrupted one");
        for m in &ma {
            assert!(m.reward.mean.is_finite() && m.kl >= 0.0 && (0.0..=1.0).contains(&m.invalid_share));
            assert!((m.loss - (cfg.kl_beta * m.kl - m.surrogate)).abs() < 1e-12);
            assert!(m.tokens >= 1.0 && m.tokens <= 17.0 && m.logprob < 0.0);
            // One update per sampled batch: the ratio is 1 up to rounding.
            assert_eq!(m.clip_fraction, 0.0);
            let expect = m.driving.mean + cfg.reward.alpha_fmt * m.format.mean;
            assert!((m.reward.mean - expect).abs() < 1e-9, "reward = driving + α_fmt·format");
        }
        // The first step's policy is the reference: KL 0 up to rounding; later steps move away from it.
        assert!(ma[0].kl < 1e-6, "{}", ma[0].kl);
        assert!(ma.iter().skip(1).any(|m| m.kl > 1e-6), "{:?}", ma.iter().map(|m| m.kl).collect::<Vec<_>>());
        // Another setting on the same run directory is refused, naming it.
        let mut other = cfg.clone();
        other.kl_beta = 0.1;
        let err = train_rft(&b, &s1, &other, &data, &RftHooks::default()).expect_err("changed settings");
        assert!(err.to_string().contains("kl_beta"), "{err}");
        // The run's checkpoint is an actor eval reads.
        let ck = RunDir::open(&b).expect("opens").latest().expect("reads").expect("a checkpoint");
        Actor::load_dir(&ck.join(ACTOR_DIR), &cpu_device()).expect("an actor checkpoint");
    }

    #[test]
    fn invalid_settings_name_the_setting() {
        let ok = RftConfig::for_preset("small");
        assert!(ok.validate().is_ok());
        let e = RftConfig { group: 1, ..ok.clone() }.validate().unwrap_err();
        assert!(e.to_string().starts_with("group is 1"), "{e}");
        let e = RftConfig { clip_range: 1.5, ..ok.clone() }.validate().unwrap_err();
        assert!(e.to_string().contains("clip_range"), "{e}");
        let e = RftConfig { temperature: 0.0, ..ok }.validate().unwrap_err();
        assert!(e.to_string().contains("temperature"), "{e}");
        assert_eq!(RftConfig::for_preset("paper").schedule.lr, 2e-6);
    }

    #[test]
    fn stats_are_population_moments() {
        let s = Stat::of(&[1.0, 2.0, 3.0]).expect("three values");
        assert!((s.mean - 2.0).abs() < 1e-12 && (s.std - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(&[]), None);
        assert_ne!(sampling_seed(7, 1, 0), sampling_seed(7, 0, 1));
    }
}
