//! Stage 1: supervised fine-tuning with Render-Teacher Alignment (paper §3.3), resumable.
//!
//! Each optimiser step draws `batch` samples (a seeded shuffle, epoch after epoch), splits them over
//! data-parallel threads that each own a replica of the actor and its autodiff graph, sums their gradients
//! (mathematically the batch's gradient) and takes one AdamW step at the schedule's learning rate. Within a
//! thread, its samples share one batched forward pass (shorter prompts padded with masked tokens); with
//! `raster_images` each sample is two rows of it (real, teacher). The loss is [`crate::losses`]' `L_SFT`, every term logged on its own.
//!
//! The run lives in a [`RunDir`]: a re-run of the same command resumes from the newest checkpoint with the
//! same weights, optimiser state, sample order and RNG position, and so writes the same loss curve an
//! uninterrupted run writes (checked by a test).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{
    action_cross_entropy, Actor, ActorConfig, ActorRequest, BatchItem, BevMode, BevSemantic, SpecialIds,
};
use drivestack_model::burn::grad_clipping::GradientClippingConfig;
use drivestack_model::burn::module::{Module, ModuleVisitor, Param};
use drivestack_model::burn::optim::{AdamWConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use drivestack_model::burn::tensor::{Device, Tensor};
use drivestack_model::cpu_device;
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_tokenizer::storage::{FitInfo, StoredCodebook};
use drivestack_tokenizer::{fit, ActionTokenizer, FitConfig, TOKENS_PER_TRAJECTORY};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{BevSwitch, Budget, MaskGrad, MseMode, OptimConfig, SftConfig, TokenNorm, Trainable};
use crate::error::{Result, TrainError};
use crate::losses::{attention_kl, camera_attention, masked_mse, rows, unit_tokens};
use crate::run::{read_json, read_weights, write_json, write_weights, RunDir, CHECKPOINT_FORMAT_VERSION, CODEBOOK_DIR};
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
    /// L_bev, the BEV semantic auxiliary loss (`None` when off; [`crate::config::LossConfig::lambda_bev`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l_bev: Option<f64>,
    /// How much the real pass's camera tokens depend on the image ([`crate::losses::token_spread`], per
    /// worker's samples; `None` with one sample per worker). A diagnostic, not a loss term: with `L_mask` it tells
    /// alignment (spread stays up) from collapse (both fall to ~0).
    #[serde(default)]
    pub cam_spread: Option<f64>,
    /// The same spread of the tokens' directions (`z/‖z‖`, in [0, 1]): what `L_mask` with `TokenNorm::Unit`
    /// compares. Near 0 means the tokens point the same way whatever the image, at any scale.
    #[serde(default)]
    pub cam_spread_unit: Option<f64>,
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

/// What a run's actor is built from: the preset's configuration, the text tokenizer (with the preset's action
/// tokens, or a checkpoint's without any), the marker ids, and the action-vocabulary layout (base and end id) the
/// codebook's tokens take.
struct ActorBase {
    config: ActorConfig,
    tok: TextTokenizer,
    special: SpecialIds,
    vocab: drivestack_tokenizer::Vocabulary,
}

/// The preset of `cfg`, from scratch or (with `init.vlm`) with a Hugging Face checkpoint's tokenizer and
/// configuration. A preset without a tokenizer of its own (`paper`) needs the checkpoint.
fn actor_base(cfg: &SftConfig) -> Result<ActorBase> {
    let mut p = preset(&cfg.preset)?;
    match &cfg.init.vlm {
        None => {
            let tok = p.tokenizer.take().ok_or_else(|| {
                TrainError::Input(format!(
                    "preset `{}` starts from Qwen3-VL weights: pass --init-vlm DIR (a Hugging Face Qwen3-VL \
                     checkpoint directory with config.json, safetensors and tokenizer.json), or use `tiny` or `small`",
                    cfg.preset
                ))
            })?;
            Ok(ActorBase { vocab: p.config.vocab, config: p.config, tok, special: p.special })
        }
        Some(dir) => {
            let tok = drivestack_model::actor::checkpoint::load_tokenizer(dir)?.ok_or_else(|| {
                TrainError::file(dir.join("tokenizer.json"), "missing: --init-vlm needs the checkpoint's tokenizer")
            })?;
            let special = SpecialIds::from_tokenizer(&tok)?;
            let mut config = p.config;
            config.vlm = drivestack_model::Qwen3VlConfig::from_file(&dir.join("config.json"))?;
            // The action tokens follow the checkpoint's tokenizer; the end token is its `<|im_end|>`.
            let vocab = drivestack_tokenizer::Vocabulary {
                base: tok.vocab_size() as u32,
                end_id: special.im_end,
                ..config.vocab
            };
            Ok(ActorBase { config, tok, special, vocab })
        }
    }
}

/// The actor configuration of a run: the preset with its head sized to the codebook and the BEV switch.
/// Returns the configuration, the text tokenizer (reading and writing the codebook's action tokens) and the
/// marker ids.
pub fn actor_config(cfg: &SftConfig, tokenizer: &ActionTokenizer) -> Result<(ActorConfig, TextTokenizer, SpecialIds)> {
    let base = actor_base(cfg)?;
    let mut config = base.config;
    let v = tokenizer.vocabulary();
    config.vocab = drivestack_tokenizer::Vocabulary { scales: v.scales, codes: v.codes, ..base.vocab };
    let tok = if cfg.init.vlm.is_some() {
        drivestack_model::actor::prompt::add_action_tokens(&base.tok, &config.vocab)?
    } else {
        base.tok
    };
    // A checkpoint's embedding may hold more rows than the action layout needs (Qwen pads its vocabulary).
    let need = config.vocab.len() as usize;
    config.vlm.text.vocab_size = if cfg.init.vlm.is_some() { config.vlm.text.vocab_size.max(need) } else { need };
    config.mode = match cfg.bev {
        BevSwitch::None => BevMode::NoBev,
        BevSwitch::Tokens => BevMode::InputOnly,
        BevSwitch::Deepstack => BevMode::DeepStack,
    };
    config.bev_semantic = (cfg.loss.lambda_bev > 0.0)
        .then_some(BevSemantic { channels: crate::bev_target::BEV_TARGET_CHANNELS, sub: cfg.loss.bev_px_per_cell });
    config.validate()?;
    Ok((config, tok, base.special))
}

/// The actor a run starts from: fresh from `cfg.seed`, or the checkpoint of `init.vlm` with fresh BEV parts;
/// then frozen where `init.trainable` says.
fn initial_actor(cfg: &SftConfig, config: &ActorConfig, tok: &TextTokenizer, special: SpecialIds) -> Result<Actor> {
    let device: Device = cpu_device().autodiff();
    let actor = match &cfg.init.vlm {
        None => Actor::new(config.clone(), special, cfg.seed, &device)?,
        Some(dir) => Actor::from_pretrained(dir, config.clone(), tok, cfg.seed, &device)?,
    };
    Ok(apply_trainable(actor, cfg.init.trainable))
}

/// Freezes what `trainable` leaves out (paper §3.1, "Training Pipeline", stage 1: the vision encoder and the BEV encoder; the
/// decoder and the projections into it train).
fn apply_trainable(mut actor: Actor, trainable: Trainable) -> Actor {
    if trainable == Trainable::Paper {
        let v = &mut actor.vlm.visual;
        v.patch_embed = v.patch_embed.clone().no_grad();
        v.pos_embed = v.pos_embed.clone().set_require_grad(false);
        v.blocks = std::mem::take(&mut v.blocks).into_iter().map(Module::no_grad).collect();
        actor.bev = actor.bev.take().map(Module::no_grad);
    }
    actor
}

/// The codebook a run trains against when it has none yet: `--codebook DIR`, else one fitted on the training
/// experts. Its layout follows the preset's vocabulary (base and end id).
fn new_codebook(cfg: &SftConfig, data: &SftData<'_>) -> Result<StoredCodebook> {
    let cb_err = |d: &Path, e: drivestack_tokenizer::CodebookError| TrainError::file(d, e.to_string());
    let base = actor_base(cfg)?.vocab;
    Ok(match &data.codebook {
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
    })
}

/// The run's codebook: the one already in the run directory, else [`new_codebook`], stored there.
fn run_codebook(run: &RunDir, cfg: &SftConfig, data: &SftData<'_>) -> Result<ActionTokenizer> {
    let dir = run.path().join(CODEBOOK_DIR);
    let cb_err = |d: &Path, e: drivestack_tokenizer::CodebookError| TrainError::file(d, e.to_string());
    if !dir.is_dir() {
        drivestack_tokenizer::save(&dir, &new_codebook(cfg, data)?).map_err(|e| cb_err(&dir, e))?;
    }
    ActionTokenizer::load(&dir).map_err(|e| cb_err(&dir, e))
}

/// `n` draws with replacement from `strata`'s indices, each weighted by the inverse size of its stratum: every
/// stratum is drawn about equally often.
fn balanced_order<K: Ord>(strata: &[K], n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    if strata.is_empty() {
        return Vec::new();
    }
    let mut sizes: BTreeMap<&K, usize> = BTreeMap::new();
    for k in strata {
        *sizes.entry(k).or_default() += 1;
    }
    let mut cumulative = Vec::with_capacity(strata.len());
    let mut total = 0.0f64;
    for k in strata {
        total += 1.0 / sizes[k] as f64;
        cumulative.push(total);
    }
    (0..n)
        .map(|_| {
            let u = rng.random::<f64>() * total;
            cumulative.partition_point(|&c| c <= u).min(strata.len() - 1)
        })
        .collect()
}

/// `items` cut into `n` consecutive chunks whose sizes differ by at most one.
pub(crate) fn balanced_chunks(items: &[usize], n: usize) -> Vec<&[usize]> {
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

/// Runs one data-parallel worker per item, in order, on the thread pool the backend's kernels use: a kernel's
/// parallel loop then runs inline on its worker's thread instead of being queued to the pool from outside it
/// (with a worker per core, every kernel waited on a cross-thread hand-off; `drivestack bench train`: 859 / 747
/// ms per step with a thread per worker, 619 / 544 ms on the pool, the runs interleaved). A panicking worker
/// is an error, not a crash.
pub(crate) fn run_workers<W: Send, T: Send>(items: Vec<W>, work: impl Fn(W) -> Result<T> + Sync) -> Vec<Result<T>> {
    items
        .into_par_iter()
        .map(|item| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(item)))
                .unwrap_or_else(|_| Err(TrainError::Input("a training thread panicked".into())))
        })
        .collect()
}

/// The loss terms of a batch (each the batch mean), as host numbers.
#[derive(Debug, Clone, Copy, Default)]
struct Terms {
    ce_r: f64,
    ce_m: f64,
    l_mask: f64,
    l_attn: f64,
    l_bev: f64,
    /// The camera-token spread (raw, of the directions) and the samples it was measured on (`None`: fewer than
    /// 2 samples).
    cam_spread: Option<(f64, f64, usize)>,
}

struct WorkerStep {
    terms: Terms,
    grads: GradientsParams,
}

/// What every worker of a step shares.
struct StepContext<'a> {
    tok: &'a TextTokenizer,
    samples: &'a [Sample],
    /// Samples in the whole batch.
    total: usize,
    cfg: &'a SftConfig,
    /// Decoder layers of `L_attn`.
    layers: &'a [usize],
}

/// `L_SFT` of `members` (indices into `samples`; one batched pass, shorter prompts padded) on `actor`, weighted by
/// their share of the batch of `total` samples, with each term's weighted value.
fn chunk_loss(actor: &Actor, cx: &StepContext<'_>, members: &[usize]) -> Result<(Tensor<1>, Terms)> {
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
        // Always: the MSE needs them, and the spread diagnostic reads them in every mode.
        camera_embeddings: true,
        camera_embeddings_merger_only: l.mask_grad == MaskGrad::Merger,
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
    // The tokens' directions, once: the spread diagnostic reads them in every mode, `TokenNorm::Unit` aligns them.
    let cam = out.camera_embeddings.map(|z| (unit_tokens(z.clone()), z));
    if let Some((zu, z)) = &cam {
        let real = |t: &Tensor<3>| if paired { rows(t.clone(), 0, 2) } else { t.clone() };
        terms.cam_spread = crate::losses::token_spread(real(z))
            .zip(crate::losses::token_spread(real(zu)))
            .map(|(r, u)| (r.into_scalar::<f32>() as f64, u.into_scalar::<f32>() as f64, members.len()));
    }
    if let Some((zu, z)) = cam.filter(|_| paired && l.mse != MseMode::Off) {
        let n_cam = z.dims()[1];
        let weights: Vec<Vec<f32>> = members
            .iter()
            .map(|&i| match l.mse {
                MseMode::Masked => samples[i].mask_weights.clone(),
                _ => vec![1.0; n_cam],
            })
            .collect();
        let z = match l.token_norm {
            TokenNorm::Raw => z,
            TokenNorm::Unit => zu,
        };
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
                attention_kl(rows(p.clone(), 0, 2), rows(p, 1, 2), l.t_attn as f32)
            })
            .collect();
        let la = Tensor::cat(per_layer, 0).mean().reshape([1]);
        terms.l_attn = value(&la);
        loss = loss + la.mul_scalar(l.lambda_attn as f32);
    }
    if l.lambda_bev > 0.0 {
        let logits = out
            .bev
            .and_then(|b| actor.bev_semantic_logits(b))
            .ok_or_else(|| TrainError::Input("loss.lambda_bev > 0 but the actor has no BEV semantic head".into()))?;
        let targets: Vec<&[u8]> = members.iter().map(|&i| samples[i].bev_target.as_slice()).collect();
        let lb = crate::bev_target::bev_bce(logits, &targets, crate::bev_target::BEV_TARGET_CHANNELS)?;
        terms.l_bev = value(&lb);
        loss = loss + lb.mul_scalar(l.lambda_bev as f32);
    }
    Ok((loss.mul_scalar(share), terms))
}

fn worker_step(actor: &Actor, cx: &StepContext<'_>, chunk: &[usize]) -> Result<WorkerStep> {
    let (loss, terms) = chunk_loss(actor, cx, chunk)?;
    Ok(WorkerStep { terms, grads: GradientsParams::from_grads(loss.sum().backward(), actor) })
}

/// The global L2 norm of `grads` over `actor`'s parameters.
pub(crate) fn grad_norm(actor: &Actor, grads: &GradientsParams) -> f64 {
    // The squared norms stay on the device; one read per step (not one per parameter tensor).
    struct Norm<'a> {
        grads: &'a GradientsParams,
        squares: Vec<Tensor<1>>,
    }
    impl ModuleVisitor for Norm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                self.squares.push(g.powi_scalar(2).sum().reshape([1]));
            }
        }
    }
    let mut v = Norm { grads, squares: Vec::new() };
    actor.visit(&mut v);
    if v.squares.is_empty() {
        return 0.0;
    }
    (Tensor::cat(v.squares, 0).sum().into_scalar::<f32>() as f64).sqrt()
}

/// Teacher-forced validation on the real images: mean cross-entropy and token accuracy.
fn validate(actor: &Actor, tok: &TextTokenizer, val: &[Sample], step: u64) -> Result<ValRecord> {
    let (mut ce, mut hit, mut seen) = (0.0f64, 0usize, 0usize);
    for s in val {
        // Validation samples are built unpaired: the forward pass is the real image's alone.
        let obs = &s.obs;
        let req = ActorRequest {
            targets: Some(s.target[..TOKENS_PER_TRAJECTORY].to_vec()),
            action_logits: true,
            ..Default::default()
        };
        let out = actor.forward(tok, obs, &req)?;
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

/// AdamW with the settings of `o` (a stage's optimiser).
pub(crate) fn optimizer(o: &OptimConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_beta_1(o.beta_1 as f32)
        .with_beta_2(o.beta_2 as f32)
        .with_epsilon(o.epsilon as f32)
        .with_weight_decay(o.weight_decay as f32)
        .with_grad_clipping((o.clip > 0.0).then_some(GradientClippingConfig::Norm(o.clip as f32)))
        .init()
}

const SAMPLER_SALT: u64 = 0x5346_5400;

/// The state of a stage-1 optimisation: samples, actor, optimiser, sampler and position.
pub struct Trainer<'c> {
    cfg: &'c SftConfig,
    tok: TextTokenizer,
    train: Vec<Sample>,
    val: Vec<Sample>,
    layers: Vec<usize>,
    workers: usize,
    device: Device,
    actor: Actor,
    optim: ModuleOptimizer,
    rng: ChaCha8Rng,
    state: TrainState,
}

impl<'c> Trainer<'c> {
    /// Renders the samples and builds a fresh actor and optimiser for `cfg` against `tokenizer`.
    fn new(cfg: &'c SftConfig, data: &SftData<'_>, tokenizer: &ActionTokenizer, say: &dyn Fn(&str)) -> Result<Self> {
        cfg.validate()?;
        let (config, tok, special) = actor_config(cfg, tokenizer)?;
        say(&format!(
            "codebook {} × {}; actor preset `{}` ({:?})",
            tokenizer.vocabulary().scales,
            tokenizer.vocabulary().codes,
            cfg.preset,
            config.mode
        ));
        let paired = cfg.loss.raster_images;
        let tg = (cfg.loss.tau as f32, cfg.loss.gamma as f32);
        let train =
            build_samples(&data.train, &config, tokenizer, paired, cfg.loss.lambda_bev > 0.0, cfg.data.stride, tg)?;
        let val = match &data.val {
            Some(v) => {
                let stride = (v.scenes.len() / cfg.data.val_max.max(1)).max(1);
                let mut s = build_samples(v, &config, tokenizer, false, false, stride, tg)?;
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
        let actor = initial_actor(cfg, &config, &tok, special)?;
        let device = actor.device();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let workers = if cfg.workers == 0 { cores } else { cfg.workers }.clamp(1, cfg.batch);
        let n_layers = config.vlm.text.num_hidden_layers;
        let layers = cfg.loss.attn_layers.iter().copied().filter(|&l| l < n_layers).collect();
        Ok(Trainer {
            cfg,
            tok,
            train,
            val,
            layers,
            workers,
            device,
            actor,
            optim: optimizer(&cfg.optim),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ SAMPLER_SALT),
            state: TrainState {
                format_version: CHECKPOINT_FORMAT_VERSION,
                step: 0,
                epoch: 0,
                order: Vec::new(),
                rng_word_pos: "0".into(),
                spent_s: 0.0,
                samples_seen: 0,
            },
        })
    }

    /// A trainer outside any run directory (benchmarks): the codebook is fitted in memory.
    pub fn in_memory(cfg: &'c SftConfig, data: &SftData<'_>) -> Result<Self> {
        let stored = new_codebook(cfg, data)?;
        let tokenizer = ActionTokenizer::new(stored.codebook, stored.vocabulary.base, stored.vocabulary.end_id)
            .map_err(|e| TrainError::Input(e.to_string()))?;
        Trainer::new(cfg, data, &tokenizer, &|_| {})
    }

    /// Data-parallel threads per step.
    pub fn workers(&self) -> usize {
        self.workers
    }

    /// Loads the weights (with their parameter ids), the optimiser state and the position of checkpoint `ck`.
    fn resume(&mut self, ck: &Path) -> Result<()> {
        let st: TrainState = read_json(&ck.join("state.json"))?;
        if st.order.iter().any(|&i| i >= self.train.len()) {
            return Err(TrainError::file(ck.join("state.json"), "sample indices beyond the training set"));
        }
        let (loaded, optim) = read_weights(ck, self.actor.clone(), optimizer(&self.cfg.optim))?;
        self.actor = apply_trainable(loaded, self.cfg.init.trainable);
        self.optim = optim;
        let pos: u128 = st
            .rng_word_pos
            .parse()
            .map_err(|_| TrainError::file(ck.join("state.json"), "rng_word_pos is not a number"))?;
        self.rng.set_word_pos(pos);
        self.state = st;
        Ok(())
    }

    /// Writes the actor (Hugging Face layout and parameter record), the optimiser state and the position into
    /// checkpoint directory `dir`.
    fn write_checkpoint(&self, dir: &Path) -> Result<()> {
        write_weights(dir, &self.actor, &self.tok, &self.optim)?;
        let mut st = self.state.clone();
        st.rng_word_pos = self.rng.get_word_pos().to_string();
        write_json(&dir.join("state.json"), &st)
    }

    /// The spent fraction of the budget.
    fn progress(&self) -> f64 {
        let st = &self.state;
        match self.cfg.budget {
            Budget::Steps(n) => st.step as f64 / n as f64,
            Budget::Minutes(m) => st.spent_s / (m * 60.0),
            Budget::Epochs(e) => st.samples_seen as f64 / (e * self.train.len() as f64),
        }
    }

    /// A new epoch's order: a seeded shuffle of every sample, or with `data.balanced` as many draws with
    /// replacement, each sample weighted by the inverse size of its stratum.
    fn epoch_order(&mut self) -> Vec<usize> {
        let n = self.train.len();
        if !self.cfg.data.balanced {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut self.rng);
            return order;
        }
        let strata: Vec<_> = self.train.iter().map(|s| s.stratum).collect();
        balanced_order(&strata, n, &mut self.rng)
    }

    /// Draws the next batch from the seeded epoch order.
    fn draw(&mut self) -> Result<Vec<usize>> {
        let mut picked = Vec::with_capacity(self.cfg.batch);
        for _ in 0..self.cfg.batch {
            if self.state.order.is_empty() {
                self.state.order = self.epoch_order();
                self.state.epoch += 1;
            }
            picked.push(self.state.order.pop().ok_or_else(|| TrainError::Input("empty sample order".into()))?);
        }
        Ok(picked)
    }

    /// One optimiser step at learning rate `lr` on the next batch: the batch means of the loss terms and the
    /// gradient norm before clipping.
    fn step_terms(&mut self, lr: f64) -> Result<(Terms, f64, usize)> {
        let picked = self.draw()?;
        let chunks = balanced_chunks(&picked, self.workers);
        let cx = StepContext {
            tok: &self.tok,
            samples: &self.train,
            total: picked.len(),
            cfg: self.cfg,
            layers: &self.layers,
        };
        let (actor, device) = (&self.actor, &self.device);
        let replicas: Vec<(Actor, &[usize])> =
            chunks.iter().map(|chunk| (actor.clone().fork(device), *chunk)).collect();
        let cx = &cx;
        let results = run_workers(replicas, |(replica, chunk)| worker_step(&replica, cx, chunk));
        let mut acc = GradientsAccumulator::new();
        let mut terms = Terms::default();
        for r in results {
            let r = r?;
            terms.ce_r += r.terms.ce_r;
            terms.ce_m += r.terms.ce_m;
            terms.l_mask += r.terms.l_mask;
            terms.l_attn += r.terms.l_attn;
            terms.l_bev += r.terms.l_bev;
            if let Some((c, u, m)) = r.terms.cam_spread {
                // Weighted by samples: the batch's mean over the workers that measured it.
                let (sum, sum_u, n) = terms.cam_spread.get_or_insert((0.0, 0.0, 0));
                *sum += c * m as f64;
                *sum_u += u * m as f64;
                *n += m;
            }
            acc.accumulate(&self.actor, r.grads);
        }
        let grads = acc.grads();
        let norm = grad_norm(&self.actor, &grads);
        self.actor = self.optim.step(lr, self.actor.clone(), grads);
        self.state.step += 1;
        self.state.samples_seen += picked.len() as u64;
        Ok((terms, norm, picked.len()))
    }

    /// One optimiser step at learning rate `lr` (benchmarks; a run uses the schedule).
    pub fn step(&mut self, lr: f64) -> Result<()> {
        self.step_terms(lr).map(|_| ())
    }
}

/// Trains stage 1 into `out` (creating or resuming the run there).
pub fn train_sft(out: &Path, cfg: &SftConfig, data: &SftData<'_>, hooks: &SftHooks<'_>) -> Result<SftOutcome> {
    cfg.validate()?;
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
    let mut t = Trainer::new(cfg, data, &tokenizer, &say)?;
    let mut checkpoint = run.latest()?;
    if let Some(ck) = &checkpoint {
        t.resume(ck)?;
        say(&format!("resuming from {} (step {})", ck.display(), t.state.step));
    }
    let resumed_from = t.state.step;
    let mut metrics = run.metrics_from(t.state.step)?;
    let save = |t: &Trainer<'_>| -> Result<PathBuf> {
        let ck = run.write_checkpoint(t.state.step, cfg.checkpoint.keep_last, cfg.checkpoint.keep_every, |dir| {
            t.write_checkpoint(dir)
        })?;
        if !t.val.is_empty() {
            run.append_val(&validate(&t.actor.valid(), &t.tok, &t.val, t.state.step)?)?;
        }
        Ok(ck)
    };
    let l = &cfg.loss;
    let ce_m_on = l.raster_images;
    let mse_on = l.raster_images && l.mse != MseMode::Off;
    let attn_on = l.raster_images && l.attn_distill && !t.layers.is_empty();
    let bev_on = l.lambda_bev > 0.0;
    let mut last = None;
    while t.progress() < 1.0 {
        let t0 = Instant::now();
        let lr = cfg.schedule.at(t.progress());
        let (terms, norm, n) = t.step_terms(lr)?;
        // The budget counts optimisation steps only: set-up, checkpoints and validation are not in it.
        t.state.spent_s += t0.elapsed().as_secs_f64();
        let m = StepMetrics {
            step: t.state.step,
            lr,
            loss: terms.ce_r
                + if ce_m_on { l.lambda_meta * terms.ce_m } else { 0.0 }
                + if mse_on { l.lambda_mask * terms.l_mask } else { 0.0 }
                + if attn_on { l.lambda_attn * terms.l_attn } else { 0.0 }
                + if bev_on { l.lambda_bev * terms.l_bev } else { 0.0 },
            ce_r: terms.ce_r,
            ce_m: ce_m_on.then_some(terms.ce_m),
            l_mask: mse_on.then_some(terms.l_mask),
            l_attn: attn_on.then_some(terms.l_attn),
            l_bev: bev_on.then_some(terms.l_bev),
            cam_spread: terms.cam_spread.map(|(sum, _, n)| sum / n.max(1) as f64),
            cam_spread_unit: terms.cam_spread.map(|(_, sum_u, n)| sum_u / n.max(1) as f64),
            grad_norm: norm,
            samples_per_s: n as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            wall_s: t.state.spent_s,
        };
        metrics.append(&m)?;
        if let Some(f) = hooks.on_step {
            f(&m, t.progress());
        }
        last = Some(m);
        if hooks.stop_after == Some(t.state.step) {
            return Ok(SftOutcome {
                steps: t.state.step,
                resumed_from,
                last,
                checkpoint,
                interrupted: true,
                samples: (t.train.len(), t.val.len()),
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
    Ok(SftOutcome {
        steps: t.state.step,
        resumed_from,
        last,
        checkpoint,
        interrupted: false,
        samples: (t.train.len(), t.val.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_scene::Map;

    use crate::test_support::world;

    /// The training data of a test run: `scenes`, no validation, a fitted codebook.
    fn data<'a>(scenes: &'a [drivestack_scene::Scene], maps: &'a BTreeMap<String, Map>) -> SftData<'a> {
        SftData {
            train: SceneSource { scenes, maps, world_seed: Some(5), images: None },
            val: None,
            identity: "test world".into(),
            codebook: None,
        }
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
    fn balanced_sampling_draws_every_stratum_about_equally() {
        // 9 samples of one stratum, 1 of another: each stratum gets about half of the draws.
        let strata = [0, 0, 0, 0, 0, 0, 0, 0, 0, 1];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let order = balanced_order(&strata, 20_000, &mut rng);
        let rare = order.iter().filter(|&&i| i == 9).count() as f64 / order.len() as f64;
        assert!((rare - 0.5).abs() < 0.02, "the rare stratum got {rare:.3} of the draws");
        assert!(order.iter().all(|&i| i < strata.len()));
    }

    #[test]
    fn a_killed_run_resumes_onto_the_uninterrupted_curve() {
        let (scenes, maps) = world();
        let data = data(&scenes, &maps);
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
        let err = train_sft(&b, &cfg, &data, &SftHooks::default()).expect_err("truncated checkpoint");
        assert!(err.to_string().contains("params.bpk"), "{err}");
    }

    #[test]
    fn each_table_vi_switch_changes_exactly_its_terms() {
        let (scenes, maps) = world();
        let data = data(&scenes, &maps);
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
        let raw = first("raw", &|c| c.loss.token_norm = TokenNorm::Raw);
        // The real pass is the same forward in every run: CE_r agrees.
        for m in [&no_ri, &unmasked, &no_mse, &no_attn] {
            assert!((m.ce_r - full.ce_r).abs() < 1e-6, "{} against {}", m.ce_r, full.ce_r);
        }
        // So does the spread of its camera tokens, a diagnostic that no switch turns off (two images differ).
        let spread = full.cam_spread.expect("two samples per worker");
        assert!(spread > 0.0, "{spread}");
        let unit = full.cam_spread_unit.expect("two samples per worker");
        assert!(unit > 0.0 && unit <= 1.0, "{unit}");
        for m in [&no_ri, &unmasked, &no_mse, &no_attn, &raw] {
            let c = m.cam_spread.expect("measured in every mode");
            assert!((c - spread).abs() < 1e-6 * spread.max(1.0), "{c} against {spread}");
            let u = m.cam_spread_unit.expect("measured in every mode");
            assert!((u - unit).abs() < 1e-6, "{u} against {unit}");
        }
        // Comparing raw tokens instead of their directions changes L_mask alone.
        assert_ne!(raw.l_mask, full.l_mask);
        assert_eq!((raw.ce_r, raw.ce_m, raw.l_attn), (full.ce_r, full.ce_m, full.l_attn));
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
        // L_bev adds its term and a head drawn after every other weight: the other terms keep their values, and
        // the total gains λ_bev · L_bev.
        let bev = first("bev", &|c| c.loss.lambda_bev = 0.5);
        assert_eq!(full.l_bev, None);
        assert_eq!((bev.ce_r, bev.ce_m, bev.l_mask, bev.l_attn), (full.ce_r, full.ce_m, full.l_mask, full.l_attn));
        let lb = bev.l_bev.expect("L_bev is on");
        assert!(lb > 0.2 && lb < 3.0, "a fresh head's BCE is near ln 2: {lb}");
        assert!((bev.loss - full.loss - 0.5 * lb).abs() < 1e-5, "{} against {} + 0.5·{lb}", bev.loss, full.loss);
    }

    /// `L_bev` trains the BEV encoder: its gradient there changes with the term, and the head gets one.
    #[test]
    fn l_bev_reaches_the_bev_encoder() {
        let (scenes, maps) = world();
        let data = data(&scenes, &maps);
        let host = |g: Option<Tensor<2>>| g.expect("a gradient").into_data().try_to_vec::<f32>().expect("f32");
        let run = |lambda_bev: f64| {
            let mut c = tiny(1);
            c.loss.lambda_bev = lambda_bev;
            let t = Trainer::in_memory(&c, &data).expect("a trainer");
            assert_eq!(t.train[0].bev_target.is_empty(), lambda_bev == 0.0, "targets only with the term");
            let cx = StepContext { tok: &t.tok, samples: &t.train, total: 2, cfg: &c, layers: &t.layers };
            let ws = worker_step(&t.actor, &cx, &[0, 1]).expect("a step");
            let queries = host(ws.grads.get::<2>(t.actor.bev.as_ref().expect("a BEV branch").queries.id));
            let head = t.actor.bev_semantic.as_ref().map(|h| ws.grads.get::<2>(h.weight.id).is_some());
            (queries, head)
        };
        let (off, no_head) = run(0.0);
        let (on, head) = run(1.0);
        assert_eq!((no_head, head), (None, Some(true)));
        let moved = off.iter().zip(&on).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(moved > 0.0, "L_bev reaches the BEV queries");
    }

    /// `mask_grad = "merger"` changes where `L_mask`'s gradient goes and nothing else: every term has the same
    /// value, the merger's gradient is the same (it receives `L_mask` in both modes), the tower's differs by
    /// exactly `L_mask`'s share.
    #[test]
    fn mask_grad_merger_keeps_l_mask_out_of_the_tower() {
        let (scenes, maps) = world();
        let data = data(&scenes, &maps);
        let host = |g: Option<Tensor<2>>| g.expect("a gradient").into_data().try_to_vec::<f32>().expect("f32");
        let run = |mode: MaskGrad, lambda_mask: f64| {
            let mut c = tiny(1);
            c.loss.mask_grad = mode;
            c.loss.lambda_mask = lambda_mask;
            let t = Trainer::in_memory(&c, &data).expect("a trainer");
            let cx = StepContext { tok: &t.tok, samples: &t.train, total: 2, cfg: &c, layers: &t.layers };
            let ws = worker_step(&t.actor, &cx, &[0, 1]).expect("a step");
            let v = &t.actor.vlm.visual;
            let tower = host(ws.grads.get::<2>(v.blocks[0].fc1.weight.id));
            let merger = host(ws.grads.get::<2>(v.merger.fc2.weight.id));
            (ws.terms, tower, merger)
        };
        let max_diff = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let (all, tower_all, merger_all) = run(MaskGrad::All, 0.02);
        let (only, tower_only, merger_only) = run(MaskGrad::Merger, 0.02);
        // The tower's gradient without L_mask: what `merger` leaves it.
        let (_, tower_none, _) = run(MaskGrad::All, 0.0);
        assert_eq!((all.ce_r, all.ce_m, all.l_attn), (only.ce_r, only.ce_m, only.l_attn));
        assert!((all.l_mask - only.l_mask).abs() < 1e-9, "{} against {}", all.l_mask, only.l_mask);
        let scale = merger_all.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(max_diff(&merger_all, &merger_only) <= 1e-5 * scale, "the merger trains on L_mask in both modes");
        let moved = max_diff(&tower_all, &tower_only);
        assert!(moved > 0.0, "with `all`, L_mask reaches the tower");
        assert!(
            max_diff(&tower_only, &tower_none) <= 1e-3 * moved,
            "with `merger` the tower's gradient is L_mask-free"
        );
    }

    /// Every float parameter of `m`, flattened in visiting order.
    fn values<M: Module>(m: &M) -> Vec<f32> {
        struct All(Vec<f32>);
        impl ModuleVisitor for All {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                self.0.extend(param.val().into_data().try_to_vec::<f32>().expect("f32"));
            }
        }
        let mut v = All(Vec::new());
        m.visit(&mut v);
        v.0
    }

    #[test]
    fn a_hugging_face_start_loads_its_weights_and_trains_only_the_paper_set() {
        let (scenes, maps) = world();
        let data = data(&scenes, &maps);
        let tmp = tempfile::tempdir().expect("temp dir");
        let hf = tmp.path().join("hf");
        let qcfg = drivestack_model::Qwen3VlConfig::preset("tiny").expect("tiny");
        drivestack_model::checkpoint::write_random_checkpoint(&qcfg, 3, &hf, drivestack_model::StoreDtype::F32)
            .expect("writes a checkpoint");
        let tok = drivestack_model::actor::prompt::train_tokenizer(160).expect("a tokenizer");
        std::fs::write(hf.join("tokenizer.json"), tok.to_json().expect("json")).expect("writes the tokenizer");

        // Without the checkpoint's tokenizer the start is refused, naming the file.
        let mut cfg = tiny(2);
        cfg.init.vlm = Some(tmp.path().to_path_buf());
        let err = Trainer::in_memory(&cfg, &data).err().expect("no tokenizer.json");
        assert!(err.to_string().contains("tokenizer.json"), "{err}");
        // `paper` has no tokenizer of its own: it needs --init-vlm.
        let err = actor_base(&SftConfig::for_preset("paper")).err().expect("paper without weights");
        assert!(err.to_string().contains("--init-vlm"), "{err}");
        assert_eq!(SftConfig::for_preset("paper").init.trainable, Trainable::Paper);

        cfg.init.vlm = Some(hf.clone());
        cfg.init.trainable = Trainable::Paper;
        let mut t = Trainer::in_memory(&cfg, &data).expect("builds from the checkpoint");
        // The decoder starts from the checkpoint: its embedding rows below the action tokens are the stored ones.
        let w = drivestack_model::WeightMap::load_dir(&hf).expect("weights");
        let stored = w.get("model.language_model.embed_tokens.weight", &[256, 64]).expect("embedding");
        let base = t.actor.config.vocab.base as usize;
        assert!(base <= 160 && t.actor.config.vocab.len() as usize <= 256);
        let embed = values(&t.actor.vlm.text.embed_tokens);
        assert_eq!(embed[..base * 64], stored.data[..base * 64]);
        let frozen = |a: &Actor| (values(&a.vlm.visual.blocks), values(&a.vlm.visual.patch_embed), values(&a.bev));
        let trained = |a: &Actor| {
            (values(&a.vlm.text.layers), values(&a.vlm.visual.merger), values(&a.bev_merger), values(&a.bev_deepstack))
        };
        let (f0, t0) = (frozen(&t.actor), trained(&t.actor));
        assert!(!f0.0.is_empty() && !f0.2.is_empty());
        t.step(1e-3).expect("a step");
        t.step(1e-3).expect("a second step");
        assert_eq!(frozen(&t.actor), f0, "the vision blocks, patch embedding and BEV encoder stay frozen");
        let t1 = trained(&t.actor);
        assert_ne!(t1.0, t0.0, "the decoder trains");
        assert_ne!(t1.1, t0.1, "the camera merger trains");
        assert_ne!(t1.2, t0.2, "the BEV merger trains");
        assert_ne!(t1.3, t0.3, "the BEV DeepStack projections train");
    }
}
