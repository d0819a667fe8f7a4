//! Stage 1: supervised fine-tuning with Render-Teacher Alignment (paper §3.3), resumable.
//!
//! Each optimiser step draws `batch` samples (a seeded shuffle, epoch after epoch), splits them over
//! data-parallel threads that each own a replica of the actor and its autodiff graph, sums their gradients
//! (mathematically the batch's gradient) and takes one AdamW step at the schedule's learning rate. Within a
//! thread, samples of equal prompt layout share one batched forward pass; with `raster_images` each sample is
//! two rows of it (real, teacher). The loss is [`crate::losses`]' `L_SFT`, every term logged on its own.
//!
//! The run lives in a [`RunDir`]: a re-run of the same command resumes from the newest checkpoint with the
//! same weights, optimiser state, sample order and RNG position, and so writes the same loss curve an
//! uninterrupted run writes (checked by a test).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{action_cross_entropy, Actor, ActorConfig, ActorRequest, BatchItem, BevMode};
use drivestack_model::burn::grad_clipping::GradientClippingConfig;
use drivestack_model::burn::module::{Module, ModuleVisitor, Param};
use drivestack_model::burn::optim::{AdamWConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use drivestack_model::burn::store::ModuleRecord;
use drivestack_model::burn::tensor::{Bytes, Device, Tensor};
use drivestack_model::cpu_device;
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_tokenizer::storage::{FitInfo, StoredCodebook};
use drivestack_tokenizer::{fit, ActionTokenizer, FitConfig, TOKENS_PER_TRAJECTORY};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{BevSwitch, Budget, MseMode, SftConfig};
use crate::error::{Result, TrainError};
use crate::losses::{attention_kl, camera_attention, masked_mse, rows};
use crate::run::{read_json, write_json, RunDir, ACTOR_DIR, CHECKPOINT_FORMAT_VERSION, CODEBOOK_DIR};
use crate::sample::{build_samples, Sample, SceneSource};

/// The data of a stage-1 run.
pub struct SftData<'a> {
    /// Training scenes.
    pub train: SceneSource<'a>,
    /// Validation scenes (validated at every checkpoint), if any.
    pub val: Option<SceneSource<'a>>,
    /// What identifies the data (dataset path and manifest checksum): a resume on other data is refused.
    pub identity: String,
    /// A codebook directory to train against instead of fitting one (copied into the run).
    pub codebook: Option<PathBuf>,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// Optimiser steps done.
    pub step: u64,
    /// The learning rate of this step.
    pub lr: f64,
    /// `L_SFT`, the total.
    pub loss: f64,
    /// CE_r.
    pub ce_r: f64,
    /// CE_m (`None` without the paired pass).
    pub ce_m: Option<f64>,
    /// L_mask (`None` when off).
    pub l_mask: Option<f64>,
    /// L_attn (`None` when off).
    pub l_attn: Option<f64>,
    /// The global L2 norm of the batch gradient before clipping.
    pub grad_norm: f64,
    /// Training samples per second of this step.
    pub samples_per_s: f64,
    /// Optimisation wall time of the run so far, over all resumes (s).
    pub wall_s: f64,
}

/// One line of `val.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValRecord {
    /// Step of the checkpoint.
    pub step: u64,
    /// Teacher-forced action cross-entropy on the real images.
    pub ce: f64,
    /// Teacher-forced token accuracy.
    pub token_accuracy: f64,
    /// Validation samples.
    pub samples: usize,
}

/// What a run reports when it stops.
#[derive(Debug, Clone)]
pub struct SftOutcome {
    /// Steps done (over all resumes).
    pub steps: u64,
    /// The step it resumed from (0: a fresh run).
    pub resumed_from: u64,
    /// The last step's metrics.
    pub last: Option<StepMetrics>,
    /// The newest checkpoint.
    pub checkpoint: Option<PathBuf>,
    /// Whether it stopped early on request ([`SftHooks::stop_after`]) instead of finishing its budget.
    pub interrupted: bool,
    /// Training and validation samples.
    pub samples: (usize, usize),
}

/// What is called after every step: its metrics and the spent fraction of the budget.
pub type StepCallback<'a> = dyn Fn(&StepMetrics, f64) + 'a;

/// Callbacks and test hooks.
#[derive(Default)]
pub struct SftHooks<'a> {
    /// Called after every step with its metrics and the spent fraction of the budget.
    pub on_step: Option<&'a StepCallback<'a>>,
    /// Called with status lines (set-up, checkpoints).
    pub on_status: Option<&'a dyn Fn(&str)>,
    /// Stops right after this step, writing nothing more, as a kill would (tests).
    pub stop_after: Option<u64>,
}

/// `state.json` of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrainState {
    format_version: u64,
    step: u64,
    epoch: u64,
    /// Sample indices left in the current epoch (drawn from the end).
    order: Vec<usize>,
    /// The sampler RNG's word position (decimal, u128).
    rng_word_pos: String,
    /// Optimisation wall time so far (s).
    spent_s: f64,
    /// Samples drawn so far.
    samples_seen: u64,
}

/// The resolved configuration file: the settings and the data they ran on.
#[derive(Serialize)]
struct Resolved<'a> {
    data_identity: &'a str,
    #[serde(flatten)]
    config: &'a SftConfig,
}

/// The actor configuration of a run: the preset with its head sized to the codebook and the BEV switch.
pub fn actor_config(cfg: &SftConfig, tokenizer: &ActionTokenizer) -> Result<(ActorConfig, TextTokenizer, Actor0)> {
    if cfg.preset == "paper" {
        return Err(TrainError::Input(
            "preset `paper` (Qwen3-VL weights via --init-vlm) is not wired into the stage-1 trainer yet; use `tiny` \
             or `small`"
                .into(),
        ));
    }
    let p = preset(&cfg.preset)?;
    let tok =
        p.tokenizer.ok_or_else(|| TrainError::Input(format!("preset `{}` has no tokenizer of its own", cfg.preset)))?;
    let mut config = p.config.clone();
    let v = tokenizer.vocabulary();
    config.vocab.scales = v.scales;
    config.vocab.codes = v.codes;
    config.vlm.text.vocab_size = config.vocab.len() as usize;
    config.mode = match cfg.bev {
        BevSwitch::None => BevMode::NoBev,
        BevSwitch::Tokens => BevMode::InputOnly,
        BevSwitch::Deepstack => BevMode::DeepStack,
    };
    config.validate().map_err(TrainError::Input)?;
    Ok((config, tok, Actor0 { special: p.special }))
}

/// What building a fresh actor needs besides its configuration.
pub struct Actor0 {
    special: drivestack_model::actor::SpecialIds,
}

/// The run's codebook: the one already in the run directory, else `--codebook DIR`, else fitted on the training
/// experts; stored in the run directory. Its layout follows the preset's vocabulary (base and end id).
fn run_codebook(run: &RunDir, cfg: &SftConfig, data: &SftData<'_>) -> Result<ActionTokenizer> {
    let dir = run.path().join(CODEBOOK_DIR);
    let cb_err = |d: &Path, e: drivestack_tokenizer::CodebookError| TrainError::file(d, e.to_string());
    if dir.join("codebook.json").exists() || dir.join("codebook.safetensors").exists() {
        return ActionTokenizer::load(&dir).map_err(|e| cb_err(&dir, e));
    }
    let base = preset(if cfg.preset == "paper" { "small" } else { &cfg.preset })?.config.vocab;
    let stored = match &data.codebook {
        Some(src) => {
            let s = drivestack_tokenizer::load(src).map_err(|e| cb_err(src, e))?;
            let vocabulary = drivestack_tokenizer::Vocabulary {
                scales: s.codebook.num_scales() as u32,
                codes: s.codebook.num_codes() as u32,
                ..base
            };
            StoredCodebook { vocabulary, ..s }
        }
        None => {
            let experts: Vec<_> = data
                .train
                .scenes
                .iter()
                .map(|s| s.future_trajectory())
                .filter(|t| t.poses.len() == drivestack_scene::trajectory::TRAJECTORY_POSES)
                .collect();
            let fit_cfg = FitConfig {
                scales: cfg.codebook.scales,
                codes: cfg.codebook.codes,
                seed: cfg.seed,
                ..FitConfig::default()
            };
            let (codebook, report) =
                fit(&experts, &fit_cfg).map_err(|e| TrainError::Input(format!("fitting the codebook: {e}")))?;
            let vocabulary = drivestack_tokenizer::Vocabulary {
                scales: codebook.num_scales() as u32,
                codes: codebook.num_codes() as u32,
                ..base
            };
            StoredCodebook {
                codebook,
                vocabulary,
                fit: Some(FitInfo {
                    config: fit_cfg,
                    report,
                    split: Some(cfg.data.split.clone()),
                    data: Some(data.identity.clone()),
                }),
            }
        }
    };
    drivestack_tokenizer::save(&dir, &stored).map_err(|e| cb_err(&dir, e))?;
    ActionTokenizer::load(&dir).map_err(|e| cb_err(&dir, e))
}

/// Groups sample indices by prompt layout: samples of one group can share a batched forward pass.
fn layout_groups(actor: &Actor, tok: &TextTokenizer, samples: &[Sample]) -> Result<Vec<usize>> {
    let mut keys: Vec<(Vec<u8>, usize)> = Vec::new();
    let mut group = Vec::with_capacity(samples.len());
    for s in samples {
        let l = actor.layout(tok, &s.obs, Some(&s.target[..TOKENS_PER_TRAJECTORY]))?;
        let key = (l.types, l.ego.unwrap_or(usize::MAX));
        let g = keys.iter().position(|k| *k == key).unwrap_or_else(|| {
            keys.push(key);
            keys.len() - 1
        });
        group.push(g);
    }
    Ok(group)
}

/// `items` cut into `n` consecutive chunks whose sizes differ by at most one.
fn balanced_chunks(items: &[usize], n: usize) -> Vec<&[usize]> {
    let n = n.clamp(1, items.len().max(1));
    let (base, extra) = (items.len() / n, items.len() % n);
    let mut out = Vec::with_capacity(n);
    let mut at = 0;
    for k in 0..n {
        let len = base + usize::from(k < extra);
        out.push(&items[at..at + len]);
        at += len;
    }
    out
}

/// The loss terms of a batch (each the batch mean), as host numbers.
#[derive(Debug, Clone, Copy, Default)]
struct Terms {
    ce_r: f64,
    ce_m: f64,
    l_mask: f64,
    l_attn: f64,
}

struct WorkerStep {
    terms: Terms,
    grads: GradientsParams,
}

/// What every worker of a step shares.
struct StepContext<'a> {
    tok: &'a TextTokenizer,
    samples: &'a [Sample],
    /// Prompt-layout group of every sample.
    group: &'a [usize],
    /// Samples in the whole batch.
    total: usize,
    cfg: &'a SftConfig,
    /// Decoder layers of `L_attn`.
    layers: &'a [usize],
}

/// `L_SFT` of `members` (indices into `samples`, one prompt layout) on `actor`, weighted by their share of the
/// batch of `total` samples, with each term's weighted value.
fn group_loss(actor: &Actor, cx: &StepContext<'_>, members: &[usize]) -> Result<(Tensor<1>, Terms)> {
    let (tok, samples, total, layers) = (cx.tok, cx.samples, cx.total, cx.layers);
    let l = &cx.cfg.loss;
    let paired = l.raster_images;
    let items: Vec<BatchItem> = members
        .iter()
        .map(|&i| BatchItem { obs: &samples[i].obs, targets: Some(&samples[i].target[..TOKENS_PER_TRAJECTORY]) })
        .collect();
    let req = ActorRequest {
        action_logits: true,
        attention_layers: if paired && l.attn_distill { layers.to_vec() } else { Vec::new() },
        camera_embeddings: paired && l.mse != MseMode::Off,
        ..Default::default()
    };
    let out = actor.forward_batch(tok, &items, &req)?;
    let logits = out.action_logits.ok_or_else(|| TrainError::Input("the actor returned no action logits".into()))?;
    let targets: Vec<Vec<u32>> = members.iter().map(|&i| samples[i].target.clone()).collect();
    let share = members.len() as f32 / total as f32;
    let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64 * share as f64;
    let mut terms = Terms::default();
    let (ce_r, mut loss) = if paired {
        let ce_r = action_cross_entropy(rows(logits.clone(), 0, 2), &targets);
        let ce_m = action_cross_entropy(rows(logits, 1, 2), &targets);
        terms.ce_m = value(&ce_m);
        (ce_r.clone(), ce_r + ce_m.mul_scalar(l.lambda_meta as f32))
    } else {
        let ce_r = action_cross_entropy(logits, &targets);
        (ce_r.clone(), ce_r)
    };
    terms.ce_r = value(&ce_r);
    if let Some(z) = out.camera_embeddings.filter(|_| paired && l.mse != MseMode::Off) {
        let n_cam = z.dims()[1];
        let weights: Vec<Vec<f32>> = members
            .iter()
            .map(|&i| match l.mse {
                MseMode::Masked => samples[i].mask_weights.clone(),
                _ => vec![1.0; n_cam],
            })
            .collect();
        let lm = masked_mse(rows(z.clone(), 0, 2), rows(z, 1, 2), &weights)?;
        terms.l_mask = value(&lm);
        loss = loss + lm.mul_scalar(l.lambda_mask as f32);
    }
    if !out.attention.is_empty() {
        let per_layer: Vec<Tensor<1>> = out
            .attention
            .iter()
            .map(|m| {
                let p = camera_attention(m.camera_probs());
                attention_kl(rows(p.clone(), 0, 2), rows(p, 1, 2), l.t_attn)
            })
            .collect();
        let la = Tensor::cat(per_layer, 0).mean().reshape([1]);
        terms.l_attn = value(&la);
        loss = loss + la.mul_scalar(l.lambda_attn as f32);
    }
    Ok((loss.mul_scalar(share), terms))
}

fn worker_step(actor: &Actor, cx: &StepContext<'_>, chunk: &[usize]) -> Result<WorkerStep> {
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for &i in chunk {
        groups.entry(cx.group[i]).or_default().push(i);
    }
    let mut losses = Vec::with_capacity(groups.len());
    let mut terms = Terms::default();
    for members in groups.values() {
        let (loss, t) = group_loss(actor, cx, members)?;
        terms.ce_r += t.ce_r;
        terms.ce_m += t.ce_m;
        terms.l_mask += t.l_mask;
        terms.l_attn += t.l_attn;
        losses.push(loss);
    }
    let loss = Tensor::cat(losses, 0).sum();
    Ok(WorkerStep { terms, grads: GradientsParams::from_grads(loss.backward(), actor) })
}

/// The global L2 norm of `grads` over `actor`'s parameters.
fn grad_norm(actor: &Actor, grads: &GradientsParams) -> f64 {
    struct Norm<'a> {
        grads: &'a GradientsParams,
        sum: f64,
    }
    impl ModuleVisitor for Norm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                self.sum += g.powi_scalar(2).sum().into_scalar::<f32>() as f64;
            }
        }
    }
    let mut v = Norm { grads, sum: 0.0 };
    actor.visit(&mut v);
    v.sum.sqrt()
}

/// Teacher-forced validation on the real images: mean cross-entropy and token accuracy.
fn validate(actor: &Actor, tok: &TextTokenizer, val: &[Sample], step: u64) -> Result<ValRecord> {
    let (mut ce, mut hit, mut seen) = (0.0f64, 0usize, 0usize);
    for s in val {
        let mut obs = s.obs.clone();
        obs.raster_front = None;
        let req = ActorRequest {
            targets: Some(s.target[..TOKENS_PER_TRAJECTORY].to_vec()),
            action_logits: true,
            ..Default::default()
        };
        let out = actor.forward(tok, &obs, &req)?;
        let logits = out.action_logits.ok_or_else(|| TrainError::Input("no action logits".into()))?;
        let pred: Vec<i64> = logits
            .clone()
            .argmax(2)
            .into_data()
            .convert::<i64>()
            .try_to_vec::<i64>()
            .map_err(|e| TrainError::Input(format!("{e:?}")))?;
        hit += pred.iter().zip(&s.target).filter(|(a, b)| **a == **b as i64).count();
        seen += s.target.len();
        ce += action_cross_entropy(logits, std::slice::from_ref(&s.target)).into_scalar::<f32>() as f64;
    }
    Ok(ValRecord {
        step,
        ce: ce / val.len().max(1) as f64,
        token_accuracy: hit as f64 / seen.max(1) as f64,
        samples: val.len(),
    })
}

fn bytes_file(path: &Path) -> Result<Bytes> {
    let v = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    Ok(Bytes::from_bytes_vec(v))
}

fn optimizer(cfg: &SftConfig) -> ModuleOptimizer {
    let o = &cfg.optim;
    AdamWConfig::new()
        .with_beta_1(o.beta_1)
        .with_beta_2(o.beta_2)
        .with_epsilon(o.epsilon)
        .with_weight_decay(o.weight_decay)
        .with_grad_clipping((o.clip > 0.0).then_some(GradientClippingConfig::Norm(o.clip)))
        .init()
}

const SAMPLER_SALT: u64 = 0x5346_5400;

/// Trains stage 1 into `out` (creating or resuming the run there).
pub fn train_sft(out: &Path, cfg: &SftConfig, data: &SftData<'_>, hooks: &SftHooks<'_>) -> Result<SftOutcome> {
    cfg.validate().map_err(TrainError::Input)?;
    let say = |m: &str| {
        tracing::info!("{m}");
        if let Some(f) = hooks.on_status {
            f(m);
        }
    };
    let run = RunDir::open(out)?;
    let resolved = toml::to_string(&Resolved { data_identity: &data.identity, config: cfg })
        .map_err(|e| TrainError::Input(format!("the configuration does not serialise: {e}")))?;
    run.write_or_check_config(&resolved)?;

    let tokenizer = run_codebook(&run, cfg, data)?;
    let (config, tok, a0) = actor_config(cfg, &tokenizer)?;
    say(&format!(
        "codebook {} × {}; actor preset `{}` ({:?})",
        tokenizer.vocabulary().scales,
        tokenizer.vocabulary().codes,
        cfg.preset,
        config.mode
    ));
    let paired = cfg.loss.raster_images;
    let tg = (cfg.loss.tau, cfg.loss.gamma);
    let train = build_samples(&data.train, &config, &tokenizer, paired, cfg.data.stride, tg)?;
    let val = match &data.val {
        Some(v) => {
            let stride = (v.scenes.len() / cfg.data.val_max.max(1)).max(1);
            let mut s = build_samples(v, &config, &tokenizer, false, stride, tg)?;
            s.truncate(cfg.data.val_max);
            s
        }
        None => Vec::new(),
    };
    if train.is_empty() {
        return Err(TrainError::Input(format!(
            "split `{}` has no scene with a full 8-pose expert future to train on",
            cfg.data.split
        )));
    }
    say(&format!("{} training and {} validation samples rendered", train.len(), val.len()));

    let device: Device = cpu_device().autodiff();
    let mut actor = Actor::new(config.clone(), a0.special, cfg.seed, &device)?;
    let mut optim = optimizer(cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ SAMPLER_SALT);
    let mut state = TrainState {
        format_version: CHECKPOINT_FORMAT_VERSION,
        step: 0,
        epoch: 0,
        order: Vec::new(),
        rng_word_pos: "0".into(),
        spent_s: 0.0,
        samples_seen: 0,
    };
    if let Some(ck) = run.latest()? {
        let st: TrainState = read_json(&ck.join("state.json"))?;
        if st.order.iter().any(|&i| i >= train.len()) {
            return Err(TrainError::file(ck.join("state.json"), "sample indices beyond the training set"));
        }
        let params = ck.join("params.bpk");
        let record = ModuleRecord::from_bytes(bytes_file(&params)?)
            .map_err(|e| TrainError::file(&params, format!("not a parameter record (truncated?): {e:?}")))?;
        actor = actor.try_load_record(record).map_err(|e| TrainError::file(&params, format!("{e:?}")))?;
        let opt = ck.join("optimizer.bpk");
        optim = optim
            .from_bytes(bytes_file(&opt)?)
            .map_err(|e| TrainError::file(&opt, format!("not an optimiser record (truncated?): {e:?}")))?;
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
    let group = layout_groups(&actor, &tok, &train)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = if cfg.workers == 0 { cores } else { cfg.workers }.clamp(1, cfg.batch);
    let n_layers = config.vlm.text.num_hidden_layers;
    let layers: Vec<usize> = cfg.loss.attn_layers.iter().copied().filter(|&l| l < n_layers).collect();

    let progress_of = |st: &TrainState| -> f64 {
        match cfg.budget {
            Budget::Steps(n) => st.step as f64 / n as f64,
            Budget::Minutes(m) => st.spent_s / (m * 60.0),
            Budget::Epochs(e) => st.samples_seen as f64 / (e * train.len() as f64),
        }
    };
    let save = |actor: &Actor, optim: &ModuleOptimizer, st: &TrainState| -> Result<PathBuf> {
        let ck = run.write_checkpoint(st.step, cfg.checkpoint.keep_last, cfg.checkpoint.keep_every, |dir| {
            actor.valid().save_dir_with(&dir.join(ACTOR_DIR), Some(&tok))?;
            let params = actor
                .clone()
                .into_record()
                .into_bytes()
                .map_err(|e| TrainError::Input(format!("parameter record: {e:?}")))?;
            drivestack_scene::dataset::atomic_write(&dir.join("params.bpk"), &params)?;
            let opt = optim.into_bytes().map_err(|e| TrainError::Input(format!("optimiser record: {e:?}")))?;
            drivestack_scene::dataset::atomic_write(&dir.join("optimizer.bpk"), &opt)?;
            write_json(&dir.join("state.json"), st)
        })?;
        if !val.is_empty() {
            run.append_val(&validate(&actor.valid(), &tok, &val, st.step)?)?;
        }
        Ok(ck)
    };

    let mut last = None;
    let mut checkpoint = run.latest()?;
    let session = Instant::now();
    let spent_before = state.spent_s;
    while progress_of(&state) < 1.0 {
        let t0 = Instant::now();
        let mut picked = Vec::with_capacity(cfg.batch);
        for _ in 0..cfg.batch {
            if state.order.is_empty() {
                let mut order: Vec<usize> = (0..train.len()).collect();
                order.shuffle(&mut rng);
                state.order = order;
                state.epoch += 1;
            }
            picked.push(state.order.pop().ok_or_else(|| TrainError::Input("empty sample order".into()))?);
        }
        let chunks = balanced_chunks(&picked, workers);
        let cx = StepContext { tok: &tok, samples: &train, group: &group, total: picked.len(), cfg, layers: &layers };
        let results: Vec<Result<WorkerStep>> = std::thread::scope(|scope| {
            let handles: Vec<_> = chunks
                .iter()
                .map(|chunk| {
                    let replica = actor.clone().fork(&device);
                    let cx = &cx;
                    scope.spawn(move || worker_step(&replica, cx, chunk))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|_| Err(TrainError::Input("a training thread panicked".into()))))
                .collect()
        });
        let mut acc = GradientsAccumulator::new();
        let mut terms = Terms::default();
        for r in results {
            let r = r?;
            terms.ce_r += r.terms.ce_r;
            terms.ce_m += r.terms.ce_m;
            terms.l_mask += r.terms.l_mask;
            terms.l_attn += r.terms.l_attn;
            acc.accumulate(&actor, r.grads);
        }
        let grads = acc.grads();
        let norm = grad_norm(&actor, &grads);
        let lr = cfg.schedule.at(progress_of(&state));
        actor = optim.step(lr, actor, grads);
        state.step += 1;
        state.samples_seen += picked.len() as u64;
        state.spent_s = spent_before + session.elapsed().as_secs_f64();
        let l = &cfg.loss;
        let (mse_on, attn_on) = (l.raster_images && l.mse != MseMode::Off, l.raster_images && l.attn_distill);
        let m = StepMetrics {
            step: state.step,
            lr,
            loss: terms.ce_r
                + if l.raster_images { l.lambda_meta * terms.ce_m } else { 0.0 }
                + if mse_on { l.lambda_mask * terms.l_mask } else { 0.0 }
                + if attn_on && !layers.is_empty() { l.lambda_attn * terms.l_attn } else { 0.0 },
            ce_r: terms.ce_r,
            ce_m: l.raster_images.then_some(terms.ce_m),
            l_mask: mse_on.then_some(terms.l_mask),
            l_attn: (attn_on && !layers.is_empty()).then_some(terms.l_attn),
            grad_norm: norm,
            samples_per_s: picked.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            wall_s: state.spent_s,
        };
        metrics.append(&m)?;
        if let Some(f) = hooks.on_step {
            f(&m, progress_of(&state));
        }
        let stop = hooks.stop_after == Some(state.step);
        last = Some(m);
        if stop {
            return Ok(SftOutcome {
                steps: state.step,
                resumed_from,
                last,
                checkpoint,
                interrupted: true,
                samples: (train.len(), val.len()),
            });
        }
        if state.step.is_multiple_of(cfg.checkpoint.every_steps) {
            checkpoint = Some(save(&actor, &optim, &state)?);
            say(&format!("checkpoint at step {}", state.step));
        }
    }
    let at_last = checkpoint.as_ref().and_then(|c| c.file_name()).map(|n| n.to_string_lossy().into_owned())
        == Some(crate::run::checkpoint_name(state.step));
    if !at_last {
        checkpoint = Some(save(&actor, &optim, &state)?);
    }
    Ok(SftOutcome {
        steps: state.step,
        resumed_from,
        last,
        checkpoint,
        interrupted: false,
        samples: (train.len(), val.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_scene::Map;
    use drivestack_world::{generate_world, WorldConfig};

    /// A 2-log world of 9 s (fast in debug builds): its scenes and maps.
    fn world() -> (Vec<drivestack_scene::Scene>, BTreeMap<String, Map>) {
        let cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
        let w = generate_world(&cfg, 5, 2, |_| ()).expect("the small world simulates");
        let maps = w.maps.iter().map(|m| (m.name.clone(), Map::new(m.clone()))).collect();
        let scenes = w.logs.iter().flat_map(|l| l.scenes.iter().cloned()).take(12).collect();
        (scenes, maps)
    }

    fn tiny(steps: u64) -> SftConfig {
        let mut c = SftConfig::for_preset("tiny");
        c.batch = 2;
        c.workers = 1;
        c.budget = Budget::Steps(steps);
        c.codebook.scales = 4;
        c.codebook.codes = 8;
        c.checkpoint.every_steps = 2;
        c.data.val_split = None;
        c
    }

    fn lines(dir: &Path) -> Vec<StepMetrics> {
        std::fs::read_to_string(dir.join(crate::run::METRICS_FILE))
            .expect("metrics")
            .lines()
            .map(|l| serde_json::from_str(l).expect("a metrics line"))
            .collect()
    }

    /// The numbers of a step that do not depend on the machine's speed.
    fn curve(m: &[StepMetrics]) -> Vec<StepMetrics> {
        m.iter().map(|m| StepMetrics { samples_per_s: 0.0, wall_s: 0.0, ..m.clone() }).collect()
    }

    #[test]
    fn a_killed_run_resumes_onto_the_uninterrupted_curve() {
        let (scenes, maps) = world();
        let data = SftData {
            train: SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5) },
            val: None,
            identity: "test world".into(),
            codebook: None,
        };
        let cfg = tiny(5);
        let tmp = tempfile::tempdir().expect("temp dir");
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let whole = train_sft(&a, &cfg, &data, &SftHooks::default()).expect("trains");
        assert_eq!(whole.steps, 5);
        assert!(!whole.interrupted);
        // Killed after step 3: the checkpoint of step 2 survives, step 3 is redone.
        let hooks = SftHooks { stop_after: Some(3), ..Default::default() };
        let cut = train_sft(&b, &cfg, &data, &hooks).expect("trains until the kill");
        assert!(cut.interrupted);
        let resumed = train_sft(&b, &cfg, &data, &SftHooks::default()).expect("resumes");
        assert_eq!(resumed.resumed_from, 2);
        assert_eq!(resumed.steps, 5);
        let (ma, mb) = (lines(&a), lines(&b));
        assert_eq!(ma.len(), 5);
        assert_eq!(curve(&ma), curve(&mb), "the resumed curve differs from the uninterrupted one");
        let last = ma.last().expect("a step");
        assert!(last.loss.is_finite() && last.ce_m.is_some() && last.l_mask.is_some() && last.l_attn.is_some());
        let expect = last.ce_r
            + last.ce_m.unwrap_or(0.0)
            + 0.02 * last.l_mask.unwrap_or(0.0)
            + 0.02 * last.l_attn.unwrap_or(0.0);
        assert!((last.loss - expect).abs() < 1e-9, "the total is the weighted sum of the terms");

        // Another setting on the same run directory is refused, naming it.
        let mut other = cfg.clone();
        other.seed = 8;
        let err = train_sft(&b, &other, &data, &SftHooks::default()).expect_err("changed settings");
        assert!(err.to_string().contains("seed"), "{err}");

        // A truncated checkpoint names its file.
        let ck = RunDir::open(&b).expect("opens").latest().expect("reads").expect("a checkpoint");
        let params = ck.join("params.bpk");
        let bytes = std::fs::read(&params).expect("reads");
        std::fs::write(&params, &bytes[..bytes.len() / 2]).expect("truncates");
        let mut longer = cfg.clone();
        longer.budget = Budget::Steps(5);
        let err = train_sft(&b, &longer, &data, &SftHooks::default()).expect_err("truncated checkpoint");
        assert!(err.to_string().contains("params.bpk"), "{err}");
    }

    #[test]
    fn each_table_vi_switch_changes_exactly_its_terms() {
        let (scenes, maps) = world();
        let data = SftData {
            train: SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(5) },
            val: None,
            identity: "test world".into(),
            codebook: None,
        };
        let tmp = tempfile::tempdir().expect("temp dir");
        let first = |name: &str, f: &dyn Fn(&mut SftConfig)| -> StepMetrics {
            let mut c = tiny(1);
            f(&mut c);
            let dir = tmp.path().join(name);
            train_sft(&dir, &c, &data, &SftHooks::default()).expect("one step");
            lines(&dir).remove(0)
        };
        let full = first("full", &|_| {});
        let no_ri = first("no_ri", &|c| {
            c.loss.raster_images = false;
            c.loss.mse = MseMode::Off;
            c.loss.attn_distill = false;
        });
        let unmasked = first("unmasked", &|c| c.loss.mse = MseMode::Unmasked);
        let no_mse = first("no_mse", &|c| c.loss.mse = MseMode::Off);
        let no_attn = first("no_attn", &|c| c.loss.attn_distill = false);
        // The real pass is the same forward in every run: CE_r agrees.
        for m in [&no_ri, &unmasked, &no_mse, &no_attn] {
            assert!((m.ce_r - full.ce_r).abs() < 1e-6, "{} against {}", m.ce_r, full.ce_r);
        }
        assert_eq!((no_ri.ce_m, no_ri.l_mask, no_ri.l_attn), (None, None, None));
        assert_eq!(unmasked.ce_m, full.ce_m);
        assert_eq!(unmasked.l_attn, full.l_attn);
        assert_ne!(unmasked.l_mask, full.l_mask, "the mask weights change L_mask");
        assert_eq!(no_mse.l_mask, None);
        assert_eq!((no_mse.ce_m, no_mse.l_attn), (full.ce_m, full.l_attn));
        assert_eq!(no_attn.l_attn, None);
        assert_eq!((no_attn.ce_m, no_attn.l_mask), (full.ce_m, full.l_mask));
        // The BEV switch changes the actor, so every term moves.
        let no_bev = first("no_bev", &|c| c.bev = BevSwitch::None);
        assert_ne!(no_bev.ce_r, full.ce_r);
    }
}
