//! Stage 3: the self-critic's training (paper §3.5), resumable, with the actor frozen.
//!
//! The run first makes its candidate data ([`crate::critic_data`]) from the actor's run and keeps it in the run
//! directory (`candidates/`: a resumed run reads it back instead of re-planning), then trains both heads on it
//! with AdamW (lr 3e-4, the paper's; 10 epochs by default): per step a batch of kept observations, each giving
//! the score loss over its candidates (SmoothL1 to the PDMS targets + the gap-weighted rank term) and the
//! refinement loss from its second-best candidate to its best. The two heads share `P_h` and train together
//! (the sum of the two losses; the paper does not say whether it trains them jointly or one after the other).
//!
//! The run directory is a checkpoint of the critic: `checkpoints/step-N/critic/` (what the planner loads) next to
//! the optimiser and the sampler state; `config.toml` names the actor checkpoint the critic serves.

use std::path::{Path, PathBuf};
use std::time::Instant;

use drivestack_model::burn::module::Module;
use drivestack_model::burn::optim::{GradientsParams, ModuleOptimizer};
use drivestack_model::burn::tensor::{Device, Tensor, TensorData};
use drivestack_model::cpu_device;
use drivestack_model::critic::loss::{refine_loss, score_loss, RANK_TEMPERATURE, RANK_WEIGHT};
use drivestack_model::critic::{Critic, CriticConfig, POSE_DIMS};
use drivestack_tokenizer::ActionTokenizer;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{Budget, CheckpointConfig, OptimConfig};
use crate::critic_data::{build_critic_data, CriticData, CriticDataConfig};
use crate::error::{Result, TrainError};
use crate::eval::{codebook_dir, resolve_checkpoint};
use crate::run::{read_json, read_training_state, write_json, write_training_state, RunDir, CHECKPOINT_FORMAT_VERSION};
use crate::sample::SceneSource;
use crate::schedule::Schedule;
use crate::sft::optimizer;

/// The directory of a critic run (and of each of its checkpoints) that holds the critic itself.
pub const CRITIC_DIR: &str = "critic";
/// The candidate data inside a critic run.
pub const CANDIDATES_DIR: &str = "candidates";

/// The whole stage-3 configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticTrainConfig {
    /// Seed of the heads' initialisation and of the observation order.
    pub seed: u64,
    /// Observations per optimiser step.
    pub batch: usize,
    /// When the run stops (over all resumes).
    pub budget: Budget,
    /// Learning-rate schedule (the paper's 3e-4).
    pub schedule: Schedule,
    /// AdamW settings.
    pub optim: OptimConfig,
    /// λ_rank.
    pub rank_weight: f64,
    /// T_r.
    pub rank_temperature: f64,
    /// Weight of the refinement loss in the sum.
    pub refine_weight: f64,
    /// The heads' sizes (`d_model` is taken from the actor).
    pub heads: CriticHeadsConfig,
    /// Which candidates the refinement head learns to move to the best one.
    #[serde(default)]
    pub refine_pairs: RefinePairs,
    /// The candidate data.
    #[serde(default)]
    pub data: CriticDataConfig,
    /// Checkpoints.
    #[serde(default)]
    pub checkpoint: CheckpointConfig,
}

/// The refinement head's training pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefinePairs {
    /// The paper's: the second-best candidate to the best.
    #[default]
    SecondBest,
    /// Every candidate to the best, the best itself included (its target is no change): the inference input is
    /// whichever candidate the score head picks, not the second-best. Measured on world 1's three critics (same
    /// candidate data): K = 4 test EPDMS with refinement 0.633 / 0.764 / 0.700 against 0.653 / 0.764 / 0.733
    /// with the paper's pairs, so not the default.
    All,
}

/// The heads' sizes and bounds (see [`CriticConfig`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticHeadsConfig {
    /// `d_h`.
    pub d_h: usize,
    /// Hidden width of the score MLP.
    pub score_hidden: usize,
    /// Refinement blocks.
    pub refine_layers: usize,
    /// Heads per attention.
    pub refine_heads: usize,
    /// Δ_max (m, m, rad).
    pub delta_max: [f64; POSE_DIMS],
}

impl Default for CriticHeadsConfig {
    fn default() -> Self {
        let c = CriticConfig::for_actor(1);
        CriticHeadsConfig {
            d_h: c.d_h,
            score_hidden: c.score_hidden,
            refine_layers: c.refine_layers,
            refine_heads: c.refine_heads,
            delta_max: c.delta_max,
        }
    }
}

impl Default for CriticTrainConfig {
    fn default() -> Self {
        CriticTrainConfig {
            seed: 7,
            batch: 8,
            budget: Budget::Epochs(10.0),
            schedule: Schedule { lr: 3e-4, warmup_ratio: 0.03, final_ratio: 0.1 },
            optim: OptimConfig { weight_decay: 1e-2, ..OptimConfig::default() },
            rank_weight: RANK_WEIGHT,
            rank_temperature: RANK_TEMPERATURE,
            refine_weight: 1.0,
            refine_pairs: RefinePairs::SecondBest,
            heads: CriticHeadsConfig::default(),
            data: CriticDataConfig::default(),
            checkpoint: CheckpointConfig { every_steps: 100, keep_last: 2, keep_every: 0 },
        }
    }
}

impl CriticTrainConfig {
    /// Checks the settings; the error names the setting.
    pub fn validate(&self) -> Result<()> {
        self.schedule.validate()?;
        self.data.validate()?;
        if self.batch == 0 {
            return Err(TrainError::setting("batch", 0, "at least 1 observation per step"));
        }
        self.budget.validate()?;
        for (name, v) in [
            ("rank_weight", self.rank_weight),
            ("rank_temperature", self.rank_temperature),
            ("refine_weight", self.refine_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) || (name == "rank_temperature" && v == 0.0) {
                return Err(TrainError::setting(name, v, "a finite value >= 0 (rank_temperature > 0)"));
            }
        }
        if self.checkpoint.every_steps == 0 {
            return Err(TrainError::setting("checkpoint.every_steps", 0, "at least 1"));
        }
        Ok(())
    }

    /// The heads' configuration for an actor of width `d_model`.
    pub fn critic_config(&self, d_model: usize) -> CriticConfig {
        let h = &self.heads;
        CriticConfig {
            d_model,
            d_h: h.d_h,
            score_hidden: h.score_hidden,
            refine_layers: h.refine_layers,
            refine_heads: h.refine_heads,
            delta_max: h.delta_max,
            ..CriticConfig::for_actor(d_model)
        }
    }
}

/// One line of a stage-3 `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriticMetrics {
    /// Optimiser steps done.
    pub step: u64,
    /// Learning rate of the step.
    pub lr: f64,
    /// The batch's loss (score + weighted refinement).
    pub loss: f64,
    /// Score loss (SmoothL1 + rank term).
    pub score_loss: f64,
    /// Refinement loss.
    pub refine_loss: f64,
    /// Share of the batch's observations whose highest predicted score is on a best-PDMS candidate.
    pub top1: f64,
    /// Wall time of the optimisation so far (s, over all resumes).
    pub wall_s: f64,
}

/// What a run ended with.
#[derive(Debug, Clone)]
pub struct CriticOutcome {
    /// Steps done (over all resumes).
    pub steps: u64,
    /// The step it resumed from (0: a fresh run).
    pub resumed_from: u64,
    /// The last step's metrics.
    pub last: Option<CriticMetrics>,
    /// The final checkpoint.
    pub checkpoint: Option<PathBuf>,
    /// Observations kept for training, and planned.
    pub kept: usize,
    /// Observations planned.
    pub planned: usize,
    /// Whether it stopped early on request.
    pub interrupted: bool,
}

/// Called after every step with its metrics and the spent fraction of the budget.
pub type CriticStepCallback<'a> = dyn Fn(&CriticMetrics, f64) + 'a;

/// Progress and test hooks.
#[derive(Default)]
pub struct CriticHooks<'a> {
    /// After every step.
    pub on_step: Option<&'a CriticStepCallback<'a>>,
    /// Status lines.
    pub on_status: Option<&'a dyn Fn(&str)>,
    /// Candidate-data progress: (observations planned, total).
    pub on_data: Option<&'a dyn Fn(usize, usize)>,
    /// Stops right after this step, writing nothing more, as a kill would (tests).
    pub stop_after: Option<u64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CriticState {
    format_version: u64,
    step: u64,
    epoch: u64,
    order: Vec<usize>,
    rng_word_pos: String,
    spent_s: f64,
    seen: u64,
}

#[derive(Serialize)]
struct Resolved<'a> {
    data_identity: &'a str,
    actor: String,
    #[serde(flatten)]
    config: &'a CriticTrainConfig,
}

/// A training observation on the device: its environment tokens, candidates and targets.
struct Item {
    env: Tensor<3>,
    trajs: Tensor<4>,
    targets: Vec<f32>,
    /// The refinement's inputs `[P, poses, 3]` and their target, the best candidate, repeated `[P, poses, 3]`.
    refine_from: Tensor<3>,
    best: Tensor<3>,
    best_set: Vec<usize>,
}

fn items(data: &CriticData, pairs: RefinePairs, device: &Device) -> Vec<Item> {
    data.sets
        .iter()
        .zip(&data.env)
        .filter_map(|(set, env)| {
            let (b, s) = set.best_two()?;
            let k = set.trajectories.len();
            let t = set.trajectories.first()?.len();
            let flat: Vec<f32> = set.trajectories.iter().flatten().flat_map(|p| p.map(|v| v as f32)).collect();
            let poses = |list: &[usize]| {
                let v: Vec<f32> =
                    list.iter().flat_map(|&i| set.trajectories[i].iter().flat_map(|p| p.map(|v| v as f32))).collect();
                Tensor::<3>::from_data(TensorData::new(v, [list.len(), t, POSE_DIMS]), device)
            };
            let from: Vec<usize> = match pairs {
                RefinePairs::SecondBest => vec![s],
                RefinePairs::All => (0..k).collect(),
            };
            let top = set.pdms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Some(Item {
                env: Tensor::<3>::from_data(TensorData::new(env.data.clone(), [1, env.shape[0], env.shape[1]]), device),
                trajs: Tensor::<4>::from_data(TensorData::new(flat, [1, k, t, POSE_DIMS]), device),
                targets: set.pdms.iter().map(|&p| p as f32).collect(),
                refine_from: poses(&from),
                best: poses(&vec![b; from.len()]),
                best_set: (0..k).filter(|&i| set.pdms[i] == top).collect(),
            })
        })
        .collect()
}

fn host(t: Tensor<1>) -> f64 {
    t.into_data().convert::<f32>().try_to_vec::<f32>().ok().and_then(|v| v.first().copied()).unwrap_or(f32::NAN) as f64
}

const ORDER_SALT: u64 = 0x4352_5400;

/// Trains the critic into `out` (creating or resuming the run there) for the actor of `actor_run` (a run
/// directory whose newest checkpoint the critic serves and whose newest checkpoints sample the candidates).
pub fn train_critic(
    out: &Path,
    actor_run: &Path,
    cfg: &CriticTrainConfig,
    src: &SceneSource<'_>,
    identity: &str,
    hooks: &CriticHooks<'_>,
) -> Result<CriticOutcome> {
    cfg.validate()?;
    let say = |m: &str| {
        tracing::info!("{m}");
        if let Some(f) = hooks.on_status {
            f(m);
        }
    };
    let served = resolve_checkpoint(actor_run)?;
    let actor_name = std::fs::canonicalize(&served).unwrap_or_else(|_| served.clone()).display().to_string();
    let run = RunDir::open(out)?;
    let resolved = toml::to_string(&Resolved { data_identity: identity, actor: actor_name, config: cfg })
        .map_err(|e| TrainError::Input(format!("the configuration does not serialise: {e}")))?;
    run.write_or_check_config(&resolved)?;
    let data_dir = run.path().join(CANDIDATES_DIR);
    let data = if CriticData::exists(&data_dir) {
        say(&format!("candidate data from {}", data_dir.display()));
        CriticData::load(&data_dir)?
    } else {
        let cb = codebook_dir(&served)?;
        let codebook = ActionTokenizer::load(&cb).map_err(|e| TrainError::file(&cb, e.to_string()))?;
        say(&format!(
            "planning candidates with the newest {} checkpoints of {}",
            cfg.data.checkpoints,
            actor_run.display()
        ));
        let data = build_critic_data(actor_run, src, &codebook, &cfg.data, hooks.on_data.unwrap_or(&|_, _| ()))?;
        data.save(&data_dir)?;
        data
    };
    say(&format!(
        "{} of {} observations kept ({:.0} % dropped by the filter), {} candidates",
        data.sets.len(),
        data.planned,
        100.0 * data.dropped_share(),
        data.sets.iter().map(|s| s.pdms.len()).sum::<usize>()
    ));
    let device: Device = cpu_device().autodiff();
    let train = items(&data, cfg.refine_pairs, &device);
    if train.is_empty() {
        return Err(TrainError::Input(format!(
            "no observation passed the candidate filter (>= {} candidates, a PDMS gap >= {}): nothing to train on",
            cfg.data.min_candidates, cfg.data.min_gap
        )));
    }
    let d_model = data.env[0].shape[1];
    let mut critic = Critic::new(cfg.critic_config(d_model), cfg.seed, &device)?;
    let mut optim: ModuleOptimizer = optimizer(&cfg.optim);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ ORDER_SALT);
    let mut state = CriticState {
        format_version: CHECKPOINT_FORMAT_VERSION,
        step: 0,
        epoch: 0,
        order: Vec::new(),
        rng_word_pos: "0".into(),
        spent_s: 0.0,
        seen: 0,
    };
    let mut checkpoint = run.latest()?;
    if let Some(ck) = &checkpoint {
        let st: CriticState = read_json(&ck.join("state.json"))?;
        if st.order.iter().any(|&i| i >= train.len()) {
            return Err(TrainError::file(ck.join("state.json"), "observation indices beyond the candidate data"));
        }
        (critic, optim) = read_training_state(ck, critic, optim)?;
        let pos: u128 = st
            .rng_word_pos
            .parse()
            .map_err(|_| TrainError::file(ck.join("state.json"), "rng_word_pos is not a number"))?;
        rng.set_word_pos(pos);
        state = st;
        say(&format!("resuming from {} (step {})", ck.display(), state.step));
    }
    let resumed_from = state.step;
    let mut metrics = run.metrics_from(state.step)?;
    let progress = |st: &CriticState| match cfg.budget {
        Budget::Steps(n) => st.step as f64 / n as f64,
        Budget::Minutes(m) => st.spent_s / (m * 60.0),
        Budget::Epochs(e) => st.seen as f64 / (e * train.len() as f64),
    };
    let save = |critic: &Critic, optim: &ModuleOptimizer, st: &CriticState, rng: &ChaCha8Rng| -> Result<PathBuf> {
        run.write_checkpoint(st.step, cfg.checkpoint.keep_last, cfg.checkpoint.keep_every, |dir| {
            critic.valid().save_dir(&dir.join(CRITIC_DIR))?;
            write_training_state(dir, critic, optim)?;
            let mut st = st.clone();
            st.rng_word_pos = rng.get_word_pos().to_string();
            write_json(&dir.join("state.json"), &st)
        })
    };
    let (mut last, mut interrupted) = (None, false);
    while progress(&state) < 1.0 {
        let t0 = Instant::now();
        let lr = cfg.schedule.at(progress(&state));
        let mut picked = Vec::with_capacity(cfg.batch);
        for _ in 0..cfg.batch.min(train.len()) {
            if state.order.is_empty() {
                let mut order: Vec<usize> = (0..train.len()).collect();
                order.shuffle(&mut rng);
                state.order = order;
                state.epoch += 1;
            }
            picked.extend(state.order.pop());
        }
        let n = picked.len() as f64;
        let (mut total, mut s_sum, mut r_sum, mut top1) = (None::<Tensor<1>>, 0.0, 0.0, 0.0);
        for &i in &picked {
            let it = &train[i];
            let env_h = critic.project(it.env.clone());
            let s = critic.score(it.trajs.clone(), critic.pool(env_h.clone()));
            let pred: Vec<f32> = s.clone().into_data().convert::<f32>().try_to_vec::<f32>().unwrap_or_default();
            let argmax = (0..pred.len()).max_by(|&a, &b| pred[a].total_cmp(&pred[b])).unwrap_or(0);
            top1 += f64::from(u8::from(it.best_set.contains(&argmax)));
            let ls = score_loss(s, std::slice::from_ref(&it.targets), cfg.rank_weight, cfg.rank_temperature)?;
            let [p, _, _] = it.refine_from.dims();
            let [_, n_env, d_h] = env_h.dims();
            let lr_ =
                refine_loss(critic.refine(it.refine_from.clone(), env_h.expand([p, n_env, d_h])), it.best.clone());
            s_sum += host(ls.clone());
            r_sum += host(lr_.clone());
            let l = (ls + lr_.mul_scalar(cfg.refine_weight)).div_scalar(n);
            total = Some(match total {
                Some(t) => t + l,
                None => l,
            });
        }
        let Some(total) = total else { break };
        let loss = host(total.clone());
        let grads = GradientsParams::from_grads(total.backward(), &critic);
        critic = optim.step(lr, critic, grads);
        state.step += 1;
        state.seen += picked.len() as u64;
        state.spent_s += t0.elapsed().as_secs_f64();
        let m = CriticMetrics {
            step: state.step,
            lr,
            loss,
            score_loss: s_sum / n,
            refine_loss: r_sum / n,
            top1: top1 / n,
            wall_s: state.spent_s,
        };
        metrics.append(&m)?;
        if let Some(f) = hooks.on_step {
            f(&m, progress(&state));
        }
        last = Some(m);
        if hooks.stop_after == Some(state.step) {
            // As a kill would: nothing more is written.
            interrupted = true;
            break;
        }
        if state.step.is_multiple_of(cfg.checkpoint.every_steps) {
            checkpoint = Some(save(&critic, &optim, &state, &rng)?);
        }
    }
    let name = crate::run::checkpoint_name(state.step);
    let saved = checkpoint.as_ref().and_then(|c| c.file_name()).is_some_and(|n| n.to_string_lossy() == name);
    if !interrupted && !saved {
        checkpoint = Some(save(&critic, &optim, &state, &rng)?);
    }
    Ok(CriticOutcome {
        steps: state.step,
        resumed_from,
        last,
        checkpoint,
        kept: train.len(),
        planned: data.planned,
        interrupted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::critic_data::CandidateSet;
    use crate::test_support::{stage1_run, world};
    use drivestack_model::critic::checkpoint::is_critic_checkpoint;
    use drivestack_model::HostTensor;

    fn config(steps: u64) -> CriticTrainConfig {
        CriticTrainConfig {
            batch: 2,
            budget: Budget::Steps(steps),
            heads: CriticHeadsConfig { d_h: 16, score_hidden: 16, refine_layers: 1, ..CriticHeadsConfig::default() },
            data: CriticDataConfig { min_candidates: 2, min_gap: 0.0, stride: 1, ..CriticDataConfig::default() },
            checkpoint: CheckpointConfig { every_steps: 2, keep_last: 2, keep_every: 0 },
            ..CriticTrainConfig::default()
        }
    }

    #[test]
    fn the_refinement_pairs_are_the_second_best_or_every_candidate_to_the_best() {
        let traj = |x: f64| (1..=8).map(|i| [x * i as f64, 0.0, 0.0]).collect::<Vec<_>>();
        let set = CandidateSet {
            token: "t".into(),
            trajectories: vec![traj(1.0), traj(2.0), traj(3.0)],
            pdms: vec![0.5, 0.9, 0.7],
            epdms: vec![0.5, 0.9, 0.7],
            sources: vec![("a".into(), true); 3],
        };
        let data = CriticData {
            config: CriticDataConfig::default(),
            actor: "a".into(),
            sources: vec!["a".into()],
            planned: 1,
            sets: vec![set],
            env: vec![HostTensor::new(vec![2, 4], vec![0.0; 8])],
        };
        let device = cpu_device();
        let x_of = |t: &Tensor<3>| -> Vec<f32> {
            let [p, n, _] = t.dims();
            let v = HostTensor::from_tensor(t.clone()).data;
            (0..p).map(|r| v[r * n * POSE_DIMS + (n - 1) * POSE_DIMS]).collect()
        };
        // The paper's: the second-best (PDMS 0.7, x = 3 per pose) to the best (0.9, x = 2).
        let it = &items(&data, RefinePairs::SecondBest, &device)[0];
        assert_eq!((x_of(&it.refine_from), x_of(&it.best)), (vec![24.0], vec![16.0]));
        // Every candidate, the best included, to the best.
        let it = &items(&data, RefinePairs::All, &device)[0];
        assert_eq!((x_of(&it.refine_from), x_of(&it.best)), (vec![8.0, 16.0, 24.0], vec![16.0; 3]));
    }

    fn lines(dir: &Path) -> Vec<CriticMetrics> {
        std::fs::read_to_string(dir.join(crate::run::METRICS_FILE))
            .expect("metrics")
            .lines()
            .map(|l| serde_json::from_str(l).expect("a metrics line"))
            .collect()
    }

    #[test]
    fn a_killed_critic_run_resumes_onto_the_uninterrupted_curve_and_its_checkpoint_loads() {
        let (scenes, maps) = world();
        let tmp = tempfile::tempdir().expect("temp dir");
        let s1 = tmp.path().join("s1");
        stage1_run(&s1, &scenes, &maps, 3);
        let src = SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5), images: None };
        let cfg = config(5);

        let a = tmp.path().join("a");
        let full = train_critic(&a, &s1, &cfg, &src, "w", &CriticHooks::default()).expect("trains");
        assert_eq!(full.steps, 5);
        assert!(full.kept > 0 && full.kept <= full.planned);
        let la = lines(&a);
        assert_eq!(la.len(), 5);
        assert!(la.iter().all(|m| m.loss.is_finite() && (0.0..=1.0).contains(&m.top1)), "{la:?}");
        let ck = full.checkpoint.expect("a final checkpoint");
        assert!(is_critic_checkpoint(&ck.join(CRITIC_DIR)));
        let critic = Critic::load_dir(&ck.join(CRITIC_DIR), &cpu_device()).expect("the critic loads");
        assert_eq!(critic.config.d_h, 16);

        let b = tmp.path().join("b");
        let hooks = CriticHooks { stop_after: Some(3), ..Default::default() };
        let cut = train_critic(&b, &s1, &cfg, &src, "w", &hooks).expect("trains until the kill");
        assert!(cut.interrupted);
        let resumed = train_critic(&b, &s1, &cfg, &src, "w", &CriticHooks::default()).expect("resumes");
        assert_eq!(resumed.resumed_from, 2, "from the checkpoint of step 2");
        let lb = lines(&b);
        assert_eq!(lb.len(), 5);
        for (x, y) in la.iter().zip(&lb) {
            assert_eq!(
                (x.step, x.loss, x.score_loss, x.refine_loss, x.top1),
                (y.step, y.loss, y.score_loss, y.refine_loss, y.top1)
            );
        }
        // Other settings on the same run are refused, naming the difference.
        let other = CriticTrainConfig { rank_weight: 0.5, ..cfg.clone() };
        let err = train_critic(&b, &s1, &other, &src, "w", &CriticHooks::default()).expect_err("refused").to_string();
        assert!(err.contains("rank_weight"), "{err}");
    }
}
