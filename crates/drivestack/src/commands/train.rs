//! `drivestack train sft`, `drivestack train rft`, `drivestack train critic` and `drivestack eval`: the three
//! stages' training into run directories (resumable) and the evaluation of a run's checkpoint next to the benchmark's baselines. The logic
//! lives in `drivestack-train`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use drivestack_pdm::evaluate::SceneSet;
use drivestack_pdm::V2Options;
use drivestack_scene::dataset::{fnv1a64, Dataset};
use drivestack_train::planner::PlannerConfig;
use drivestack_train::sample::SceneSource;
use drivestack_train::{
    train_critic, train_rft, train_sft, Budget, CriticHooks, CriticMetrics, CriticTrainConfig, RftConfig, RftData,
    RftHooks, RftMetrics, SftConfig, SftData, SftHooks, StepMetrics,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::bench::Measurement;

/// Training stages.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Stage 1: supervised fine-tuning with Render-Teacher Alignment (paper §3.3). Re-running the same command
    /// on the same --out resumes from its newest checkpoint.
    Sft(SftArgs),
    /// Stage 2: reinforcement fine-tuning with GRPO (paper §3.4) from a stage-1 run: K candidates per observation
    /// sampled from one prefill, each scored alone by the NAVSIM scorer ((NC + TTC + DAC)/3 + 0.2 r_fmt by
    /// default), group-relative advantages, the clipped surrogate and a k3 KL to the frozen stage-1 policy.
    /// Re-running the same command on the same --out resumes from its newest checkpoint.
    Rft(RftArgs),
    /// Stage 3: the self-critic (paper §3.5) for a stage-1 or stage-2 run: its newest checkpoints plan the
    /// training scenes (greedy and sampled candidates, each scored by the NAVSIM scorer; observations without a
    /// clear best-to-worst PDMS gap dropped), then the score head and the bounded refinement head train on the
    /// actor's environment tokens with the actor frozen. Re-running the same command resumes.
    Critic(CriticArgs),
}

#[derive(Debug, Args)]
pub struct CriticArgs {
    /// The actor's run directory: its newest checkpoint is the actor the critic serves, its newest
    /// checkpoints sample the candidates.
    #[arg(long)]
    pub actor: PathBuf,
    /// The dataset (`drivestack generate` or `navsim import`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The run directory (created, or resumed when it holds a run).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file of settings (`CriticTrainConfig`; see the run directory's config.toml for every key); flags
    /// below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Every this many training scenes are planned (default 2).
    #[arg(long)]
    pub stride: Option<usize>,
    /// The smallest best-to-worst PDMS gap of a kept observation (default 0.2).
    #[arg(long)]
    pub min_gap: Option<f64>,
    /// Stop planning candidates after this many minutes; the observations planned by then are the data.
    #[arg(long)]
    pub data_minutes: Option<f64>,
    /// The split the candidates come from (default train).
    #[arg(long)]
    pub split: Option<String>,
    /// Seed of the heads' initialisation and of the observation order.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print one JSON object per step instead of a progress bar.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RftArgs {
    /// The stage-1 run directory (its newest checkpoint) or a checkpoint directory: the starting policy and the
    /// frozen reference; its run's codebook is copied into --out.
    #[arg(long)]
    pub init: PathBuf,
    /// The dataset (`drivestack generate` or `navsim import`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The run directory (created, or resumed when it holds a run).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file of settings (`RftConfig`; see the run directory's config.toml for every key); flags below
    /// override it. Without it the defaults of the stage-1 run's preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The training split.
    #[arg(long)]
    pub split: Option<String>,
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Peak learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Observations per optimiser step.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Candidates per observation (K, the group).
    #[arg(long)]
    pub group: Option<usize>,
    /// Sampling temperature.
    #[arg(long)]
    pub temperature: Option<f64>,
    /// Sample under the action grammar (default: the whole vocabulary, so the format reward means something).
    #[arg(long)]
    pub grammar: bool,
    /// Data-parallel training threads (0: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// A checkpoint every this many steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Seed of the observation order and the sampling.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print one JSON object per step instead of a progress bar.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct SftArgs {
    /// The dataset (`drivestack generate` or `navsim import`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The run directory (created, or resumed when it holds a run).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file of settings (`SftConfig`; see the run directory's config.toml for every key); flags below
    /// override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Actor preset: tiny, small (from scratch on the CPU) or paper (needs --init-vlm).
    #[arg(long)]
    pub preset: Option<String>,
    /// Start the vision tower and the decoder from this Hugging Face Qwen3-VL checkpoint directory (config.json,
    /// safetensors, tokenizer.json); the action tokens are appended to its vocabulary and the preset gives the
    /// BEV encoder, image sizes and cameras. Required by `paper`, which then trains as the paper's stage 1 does
    /// (vision encoder and BEV encoder frozen; `init.trainable` in the config).
    #[arg(long)]
    pub init_vlm: Option<PathBuf>,
    /// The training split.
    #[arg(long)]
    pub split: Option<String>,
    /// The validation split (validated at every checkpoint); `none` for no validation.
    #[arg(long)]
    pub val_split: Option<String>,
    /// Train against this codebook directory instead of fitting one on the training split.
    #[arg(long)]
    pub codebook: Option<PathBuf>,
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Data-parallel training threads (0: one per core).
    #[arg(long)]
    pub workers: Option<usize>,
    /// A checkpoint every this many steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Seed of the weights, the sample order and the codebook.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Balanced sampling over driving commands and perception situations (`data.balanced`).
    #[arg(long)]
    pub balanced: bool,
    /// Print one JSON object per step instead of a progress bar.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run directory (its newest checkpoint) or a checkpoint directory.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The dataset.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The evaluated split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Where eval.csv, eval.txt and plans.csv go (default: the --checkpoint directory as given, i.e. the run
    /// directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Neighbours of the ego-knn baseline.
    #[arg(long, default_value_t = 5)]
    pub knn: usize,
    /// Score without navsim's human penalty filter.
    #[arg(long)]
    pub no_human_filter: bool,
    /// Evaluate the run's checkpoint with the lowest validation cross-entropy instead of its newest.
    #[arg(long)]
    pub best: bool,
    /// Print exactly one JSON summary object.
    #[arg(long)]
    pub json: bool,
    /// Candidates per scene: the greedy plan plus K − 1 sampled ones (all K sampled with --sample). Adds the
    /// best-of-K oracle row (the candidate with the best true EPDMS per scene) and the sampled candidates' mean
    /// driving reward (NC + TTC + DAC)/3; the summary stays the greedy plan's. For a critic run (`train critic`)
    /// the summary is the critic's choice among K grammar-masked candidates (default 4; `--k 1`: the greedy plan,
    /// scored and maybe refined), with the greedy plan as a row of its own.
    #[arg(long)]
    pub k: Option<usize>,
    #[command(flatten)]
    pub gate: GateArgs,
    /// With --k: K sampled candidates and no greedy one.
    #[arg(long)]
    pub sample: bool,
    /// Sampling temperature of the candidates.
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f32,
    /// Sample the candidates under the action grammar (default: the whole vocabulary, as stage 2 samples, so
    /// some candidates may not decode; they count 0).
    #[arg(long)]
    pub grammar: bool,
    /// Seed of the candidates' sampling.
    #[arg(long, default_value_t = 0)]
    pub sample_seed: u64,
    /// For a critic run: the paper's Fig. S1 sweep instead of one evaluation — K = 1…N candidates (default N = 6),
    /// refinement off and on, each setting's EPDMS, PDMS and median planning latency beside the best-of-K oracle
    /// and the baselines (sweep.csv and sweep.txt in --out).
    #[arg(long, num_args = 0..=1, default_missing_value = "6", value_name = "N", conflicts_with_all = ["k", "sample", "no_refine", "best"])]
    pub sweep_k: Option<usize>,
}

/// A training verb's progress bar: a per-mille bar with its message, hidden under `--json`.
fn stage_bar(json: bool) -> ProgressBar {
    let bar = if json { ProgressBar::hidden() } else { ProgressBar::new(1000) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {percent:>3}% ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// The scenes of a training verb's split `split` of `ds` (opened from `dir`); an empty split is an error naming
/// it.
fn training_split(ds: &Dataset, dir: &Path, split: &str) -> Result<SceneSet> {
    let set = SceneSet::load(ds, Some(split)).map_err(anyhow::Error::msg)?;
    if set.scenes.is_empty() {
        bail!("{}: split `{split}` has no scenes", dir.display());
    }
    Ok(set)
}

/// The budget flags every training stage takes (at most one of them).
#[derive(Debug, Args)]
pub struct BudgetArgs {
    /// Wall-clock budget of the optimisation steps over all resumes (set-up, and stage 3's candidate planning,
    /// excluded).
    #[arg(long, conflicts_with_all = ["steps", "epochs"])]
    pub minutes: Option<f64>,
    /// Number of optimiser steps.
    #[arg(long, conflicts_with_all = ["minutes", "epochs"])]
    pub steps: Option<u64>,
    /// Passes over the training observations (stage 3: the kept ones; its default is the paper's 10).
    #[arg(long, conflicts_with_all = ["minutes", "steps"])]
    pub epochs: Option<f64>,
}

impl BudgetArgs {
    /// Sets `budget` from the flag given, if any.
    pub fn apply(&self, budget: &mut Budget) {
        if let Some(m) = self.minutes {
            *budget = Budget::Minutes(m);
        }
        if let Some(n) = self.steps {
            *budget = Budget::Steps(n);
        }
        if let Some(e) = self.epochs {
            *budget = Budget::Epochs(e);
        }
    }
}

/// The critic planner's gate switches, shared by `eval` and `plan`.
#[derive(Debug, Args)]
pub struct GateArgs {
    /// For a critic run: the gate's threshold δ_s (a best candidate scored below it is refined).
    #[arg(long, default_value_t = 0.8)]
    pub delta_s: f32,
    /// For a critic run: never refine (take the best-scored candidate as it is).
    #[arg(long)]
    pub no_refine: bool,
    /// For a critic run: keep a refined plan only when the score head rates it above its candidate.
    #[arg(long, conflicts_with = "no_refine")]
    pub refine_check: bool,
}

impl GateArgs {
    /// `config` with these switches.
    pub fn apply(&self, config: PlannerConfig) -> PlannerConfig {
        PlannerConfig { refine: !self.no_refine, delta_s: self.delta_s, refine_check: self.refine_check, ..config }
    }
}

/// What identifies a dataset for a run: its path and its manifest's checksum.
fn identity(dir: &Path) -> Result<String> {
    let manifest = dir.join("manifest.json");
    let bytes = std::fs::read(&manifest).with_context(|| format!("reading {}", manifest.display()))?;
    Ok(format!("{} (manifest {:016x})", dir.display(), fnv1a64(&bytes)))
}

fn resolve(args: &SftArgs) -> Result<SftConfig> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<SftConfig>(&text)
                .with_context(|| format!("{}: not a stage-1 configuration", p.display()))?
        }
        None => SftConfig::for_preset(args.preset.as_deref().unwrap_or("small")),
    };
    if let Some(p) = &args.preset {
        cfg.preset = p.clone();
    }
    if let Some(d) = &args.init_vlm {
        cfg.init.vlm = Some(d.clone());
    }
    if let Some(s) = &args.split {
        cfg.data.split = s.clone();
    }
    if let Some(v) = &args.val_split {
        cfg.data.val_split = (v != "none").then(|| v.clone());
    }
    args.budget.apply(&mut cfg.budget);
    if let Some(w) = args.workers {
        cfg.workers = w;
    }
    if let Some(c) = args.checkpoint_every {
        cfg.checkpoint.every_steps = c;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if args.balanced {
        cfg.data.balanced = true;
    }
    if let Err(e) = cfg.validate() {
        bail!("{e}");
    }
    Ok(cfg)
}

pub fn run(cmd: &TrainCommand) -> Result<ExitCode> {
    match cmd {
        TrainCommand::Sft(a) => sft(a),
        TrainCommand::Rft(a) => rft(a),
        TrainCommand::Critic(a) => critic(a),
    }
}

fn resolve_critic(args: &CriticArgs) -> Result<CriticTrainConfig> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<CriticTrainConfig>(&text)
                .with_context(|| format!("{}: not a stage-3 configuration", p.display()))?
        }
        None => CriticTrainConfig::default(),
    };
    args.budget.apply(&mut cfg.budget);
    if let Some(s) = args.stride {
        cfg.data.stride = s;
    }
    if let Some(g) = args.min_gap {
        cfg.data.min_gap = g;
    }
    if let Some(m) = args.data_minutes {
        cfg.data.max_minutes = Some(m);
    }
    if let Some(s) = &args.split {
        cfg.data.split = s.clone();
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Err(e) = cfg.validate() {
        bail!("{e}");
    }
    Ok(cfg)
}

fn critic(args: &CriticArgs) -> Result<ExitCode> {
    let cfg = resolve_critic(args)?;
    let ds = Dataset::open(&args.dataset)?;
    let train = training_split(&ds, &args.dataset, &cfg.data.split)?;
    let src = SceneSource {
        scenes: &train.scenes,
        maps: &train.maps,
        world_seed: ds.manifest().seed,
        images: Some(ds.dir()),
    };
    let bar = stage_bar(args.json);
    let json = args.json;
    let on_data = |done: usize, total: usize| {
        bar.set_position((1000 * done / total.max(1)) as u64);
        bar.set_message(format!("planning candidates: {done} of {total} observations"));
    };
    let on_step = |m: &CriticMetrics, progress: f64| {
        if json {
            if let Ok(line) = serde_json::to_string(m) {
                println!("{line}");
            }
        } else {
            bar.set_position((progress.clamp(0.0, 1.0) * 1000.0) as u64);
            bar.set_message(format!(
                "step {} score loss {:.4} refine loss {:.4} top-1 {:.2}",
                m.step, m.score_loss, m.refine_loss, m.top1
            ));
        }
    };
    let on_status = |s: &str| {
        if json {
            eprintln!("{s}");
        } else {
            bar.println(s);
        }
    };
    let hooks =
        CriticHooks { on_step: Some(&on_step), on_status: Some(&on_status), on_data: Some(&on_data), stop_after: None };
    let out = train_critic(&args.out, &args.actor, &cfg, &src, &identity(&args.dataset)?, &hooks)?;
    bar.finish_and_clear();
    if !json {
        println!(
            "trained {} steps (resumed from {}) on {} of {} observations; checkpoint {}",
            out.steps,
            out.resumed_from,
            out.kept,
            out.planned,
            out.checkpoint.as_ref().map_or("-".into(), |p| p.display().to_string())
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The preset of the stage-1 run that `init` (a run or a checkpoint directory) belongs to, from its config.toml
/// (`small` when it has none, e.g. a bare checkpoint).
fn init_preset(init: &Path) -> Result<String> {
    for cfg in [init.join("config.toml"), init.join("../../config.toml")] {
        if let Ok(text) = std::fs::read_to_string(&cfg) {
            let v: toml::Value = toml::from_str(&text).with_context(|| format!("{}: not TOML", cfg.display()))?;
            if let Some(p) = v.get("preset").and_then(|p| p.as_str()) {
                return Ok(p.to_string());
            }
        }
    }
    Ok("small".into())
}

fn resolve_rft(args: &RftArgs) -> Result<RftConfig> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<RftConfig>(&text)
                .with_context(|| format!("{}: not a stage-2 configuration", p.display()))?
        }
        None => RftConfig::for_preset(&init_preset(&args.init)?),
    };
    if let Some(s) = &args.split {
        cfg.data.split = s.clone();
    }
    args.budget.apply(&mut cfg.budget);
    if let Some(lr) = args.lr {
        cfg.schedule.lr = lr;
    }
    if let Some(b) = args.batch {
        cfg.batch = b;
    }
    if let Some(k) = args.group {
        cfg.group = k;
    }
    if let Some(t) = args.temperature {
        cfg.temperature = t;
    }
    if args.grammar {
        cfg.grammar = true;
    }
    if let Some(w) = args.workers {
        cfg.workers = w;
    }
    if let Some(c) = args.checkpoint_every {
        cfg.checkpoint.every_steps = c;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Err(e) = cfg.validate() {
        bail!("{e}");
    }
    Ok(cfg)
}

fn rft(args: &RftArgs) -> Result<ExitCode> {
    let cfg = resolve_rft(args)?;
    let ds = Dataset::open(&args.dataset)?;
    let train = training_split(&ds, &args.dataset, &cfg.data.split)?;
    let data = RftData {
        train: SceneSource {
            scenes: &train.scenes,
            maps: &train.maps,
            world_seed: ds.manifest().seed,
            images: Some(ds.dir()),
        },
        identity: identity(&args.dataset)?,
    };
    let bar = stage_bar(args.json);
    let json = args.json;
    let on_step = |m: &RftMetrics, progress: f64| {
        if json {
            if let Ok(line) = serde_json::to_string(m) {
                println!("{line}");
            }
        } else {
            bar.set_position((progress.clamp(0.0, 1.0) * 1000.0) as u64);
            bar.set_message(format!(
                "step {} reward {:.3} driving {:.3} invalid {:.0} % KL {:.4}",
                m.step,
                m.reward.mean,
                m.driving.mean,
                100.0 * m.invalid_share,
                m.kl
            ));
        }
    };
    let on_status = |s: &str| {
        if json {
            eprintln!("{s}");
        } else {
            bar.println(s);
        }
    };
    let hooks = RftHooks { on_step: Some(&on_step), on_status: Some(&on_status), stop_after: None };
    let out = train_rft(&args.out, &args.init, &cfg, &data, &hooks)?;
    bar.finish_and_clear();
    if !json {
        let last = out.last.as_ref();
        println!(
            "trained {} steps (resumed from {}) on {} observations; last reward {}; checkpoint {}",
            out.steps,
            out.resumed_from,
            out.observations,
            last.map_or("-".into(), |m| format!("{:.4}", m.reward.mean)),
            out.checkpoint.as_ref().map_or("-".into(), |p| p.display().to_string())
        );
        println!(
            "evaluate: drivestack eval --checkpoint {} --dataset {} --k 3 --sample",
            args.out.display(),
            args.dataset.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn sft(args: &SftArgs) -> Result<ExitCode> {
    let cfg = resolve(args)?;
    let ds = Dataset::open(&args.dataset)?;
    let seed = ds.manifest().seed;
    let train = training_split(&ds, &args.dataset, &cfg.data.split)?;
    let val = match &cfg.data.val_split {
        Some(v) if ds.splits().any(|s| s == v) => Some(SceneSet::load(&ds, Some(v)).map_err(anyhow::Error::msg)?),
        _ => None,
    };
    let data = SftData {
        train: SceneSource { scenes: &train.scenes, maps: &train.maps, world_seed: seed, images: Some(ds.dir()) },
        val: val.as_ref().map(|v| SceneSource {
            scenes: &v.scenes,
            maps: &v.maps,
            world_seed: seed,
            images: Some(ds.dir()),
        }),
        identity: identity(&args.dataset)?,
        codebook: args.codebook.clone(),
    };
    let bar = stage_bar(args.json);
    let json = args.json;
    let on_step = |m: &StepMetrics, progress: f64| {
        if json {
            if let Ok(line) = serde_json::to_string(m) {
                println!("{line}");
            }
        } else {
            bar.set_position((progress.clamp(0.0, 1.0) * 1000.0) as u64);
            bar.set_message(format!("step {} loss {:.4} ({:.1} samples/s)", m.step, m.loss, m.samples_per_s));
        }
    };
    let on_status = |s: &str| {
        if json {
            eprintln!("{s}");
        } else {
            bar.println(s);
        }
    };
    let hooks = SftHooks { on_step: Some(&on_step), on_status: Some(&on_status), stop_after: None };
    let out = train_sft(&args.out, &cfg, &data, &hooks)?;
    bar.finish_and_clear();
    if !json {
        let last = out.last.as_ref();
        println!(
            "trained {} steps (resumed from {}) on {} samples; last loss {}; checkpoint {}",
            out.steps,
            out.resumed_from,
            out.samples.0,
            last.map_or("-".into(), |m| format!("{:.4}", m.loss)),
            out.checkpoint.as_ref().map_or("-".into(), |p| p.display().to_string())
        );
        println!("evaluate: drivestack eval --checkpoint {} --dataset {}", args.out.display(), args.dataset.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `eval --sweep-k`: the critic planner over K = 1…`max_k`, refinement off and on.
fn sweep(
    args: &EvalArgs,
    checkpoint: &Path,
    set: &SceneSet,
    train: &[drivestack_scene::Scene],
    ds: &Dataset,
    max_k: usize,
    opts: V2Options,
) -> Result<ExitCode> {
    if !drivestack_train::planner::is_critic_run(checkpoint) {
        bail!("{}: --sweep-k needs a critic run (`drivestack train critic` writes one)", checkpoint.display());
    }
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        let steps = drivestack_train::sweep::sweep_progress_steps(set.scenes.len(), max_k);
        crate::commands::score::progress_bar(steps, "sweeping K")
    };
    let planner = args.gate.apply(PlannerConfig { temperature: args.temperature, ..Default::default() });
    let inputs = drivestack_train::eval::EvalInputs {
        set,
        train,
        world_seed: ds.manifest().seed,
        images: Some(ds.dir()),
        planner,
    };
    let report =
        drivestack_train::sweep::sweep_k(checkpoint, &inputs, max_k, args.knn, opts, args.sample_seed, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let out = args.out.clone().unwrap_or_else(|| args.checkpoint.clone());
    let written = report.write(&out)?;
    if args.json {
        let rows: Vec<serde_json::Value> = report
            .rows
            .iter()
            .map(|r| {
                let oracle = report.oracles.iter().find(|(k, _)| *k == r.k).map(|(_, s)| s.means.score);
                serde_json::json!({
                    "k": r.k, "refine": r.refine, "epdms": r.summary.means.score, "pdms": r.summary.pdms_v1,
                    "latency_ms": r.latency_ms, "refined_share": r.refined_share, "oracle_epdms": oracle,
                })
            })
            .collect();
        let baselines: serde_json::Map<String, serde_json::Value> =
            report.baselines.iter().map(|(n, s)| (n.clone(), s.means.score.into())).collect();
        println!("{}", serde_json::json!({ "sweep": rows, "baselines": baselines, "scenes": set.scenes.len() }));
    } else {
        print!("{}", report.table());
        for w in written {
            println!("wrote {}", w.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The train split's scenes, which ego-knn is fitted on; a dataset without a train split (an imported NAVSIM
/// test split) has none, and the evaluation leaves ego-knn out, saying so on stderr.
pub fn knn_scenes(ds: &Dataset) -> Result<Vec<drivestack_scene::Scene>> {
    if !ds.splits().any(|s| s == "train") {
        eprintln!("{}: no train split, so no ego-knn baseline", ds.dir().display());
        return Ok(Vec::new());
    }
    Ok(drivestack_pdm::baselines::train_scenes(ds)?)
}

/// `drivestack eval`: a run's checkpoint (an actor, or a critic with its actor) on a split beside the baselines.
pub fn eval(args: &EvalArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dataset)?;
    let set = SceneSet::load(&ds, Some(&args.split)).map_err(anyhow::Error::msg)?;
    if set.scenes.is_empty() {
        bail!("{}: split `{}` has no scenes", args.dataset.display(), args.split);
    }
    let train = knn_scenes(&ds)?;
    let checkpoint =
        if args.best { drivestack_train::eval::best_checkpoint(&args.checkpoint)? } else { args.checkpoint.clone() };
    let critic = drivestack_train::planner::is_critic_run(&checkpoint);
    let k = args.k.unwrap_or(if critic { PlannerConfig::default().k } else { 1 });
    // `--k 1` alone is the greedy plan; `--k 0` reaches the library's check and is refused there.
    let candidates = (k != 1 || args.sample || critic).then_some(drivestack_train::eval::CandidateOptions {
        k,
        sample_only: args.sample,
        temperature: args.temperature,
        grammar: args.grammar,
        seed: args.sample_seed,
    });
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        let steps = drivestack_train::eval::progress_steps(set.scenes.len(), candidates.is_some(), critic);
        crate::commands::score::progress_bar(steps, "planning and scoring")
    };
    let opts = V2Options { human_filter: !args.no_human_filter };
    if let Some(max_k) = args.sweep_k {
        return sweep(args, &checkpoint, &set, &train, &ds, max_k, opts);
    }
    let planner = args.gate.apply(PlannerConfig { k, temperature: args.temperature, ..Default::default() });
    let inputs = drivestack_train::eval::EvalInputs {
        set: &set,
        train: &train,
        world_seed: ds.manifest().seed,
        images: Some(ds.dir()),
        planner,
    };
    let report =
        drivestack_train::eval::evaluate_checkpoint(&checkpoint, &inputs, args.knn, opts, candidates, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let out = args.out.clone().unwrap_or_else(|| args.checkpoint.clone());
    let written = report.write(&out)?;
    let s = report.actor();
    if args.json {
        let keys = |s: &drivestack_pdm::evaluate::Summary| {
            let m = &s.means;
            serde_json::json!({
                "epdms": m.score, "pdms": s.pdms_v1, "nc": m.nc, "dac": m.dac, "ddc": m.ddc, "tlc": m.tlc,
                "ep": m.ep, "ttc": m.ttc, "lk": m.lk, "hc": m.hc, "ec": m.ec, "scenes": s.scenes,
            })
        };
        let mut v = keys(s);
        if let Some(c) = &report.candidates {
            v["k"] = c.k.into();
            v["best_of_k"] = keys(&c.best_of_k_summary);
            v["sampled_driving_reward"] = c.sampled_driving_reward.into();
            v["sampled_invalid_share"] = c.sampled_invalid_share.into();
            let consensus: serde_json::Map<String, serde_json::Value> =
                c.consensus.iter().map(|(p, s)| (p.planner.clone(), keys(s))).collect();
            v["consensus"] = consensus.into();
        }
        if let Some(n) = &report.bev_iou {
            let iou: serde_json::Map<String, serde_json::Value> =
                n.iou().into_iter().map(|(name, x)| (name.to_string(), x.into())).collect();
            v["bev_iou"] = iou.into();
        }
        println!("{v}");
    } else {
        print!("{}", report.table());
        if let Some(c) = &report.candidates {
            println!(
                "{} candidates per scene ({}, temperature {}, {}): sampled driving reward (NC + TTC + DAC)/3 {:.3}, \
                 {:.1} % of the sampled candidates do not decode",
                c.k,
                if args.sample { "all sampled" } else { "greedy + sampled" },
                args.temperature,
                if args.grammar || critic { "grammar-masked" } else { "unconstrained" },
                c.sampled_driving_reward,
                100.0 * c.sampled_invalid_share
            );
        }
        if !report.choices.is_empty() {
            let refined = report.choices.iter().filter(|c| c.refined).count();
            let greedy = report.choices.iter().filter(|c| c.chosen == 0 && !c.refined).count();
            println!(
                "critic: {} scenes took the greedy plan, {} another candidate, {} a refined one (δ_s {})",
                greedy,
                report.choices.len() - greedy - refined,
                refined,
                args.gate.delta_s
            );
        }
        let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        println!("\n{} scenes of split `{}`; written: {}", s.scenes, args.split, names.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Args)]
pub struct BenchTrainArgs {
    /// Actor preset (`tiny`, `small`).
    #[arg(long, default_value = "small")]
    pub preset: String,
    /// Measured steps (after one warm-up step).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

pub fn bench(args: &BenchTrainArgs) -> Result<ExitCode> {
    let b = drivestack_train::bench::run(&args.preset, args.runs)
        .with_context(|| format!("benchmarking stage-1 steps of the `{}` preset", args.preset))?;
    let per_s: Vec<f64> = b.step_ms.iter().map(|ms| b.batch as f64 / (ms / 1e3)).collect();
    Measurement::from_values(&format!("train_step_{}", b.preset), "ms", &b.step_ms)
        .with("batch", b.batch)
        .with("workers", b.workers)
        .print(args.json);
    Measurement::from_values(&format!("train_samples_per_s_{}", b.preset), "samples/s", &per_s)
        .with("batch", b.batch)
        .with("workers", b.workers)
        .print(args.json);
    Ok(ExitCode::SUCCESS)
}
