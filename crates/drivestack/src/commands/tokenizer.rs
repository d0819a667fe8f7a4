//! `drivestack tokenizer fit|eval`: fit the action codebook on a dataset split, and measure how well it
//! reconstructs the expert (ADE / FDE, and the scorer's EPDMS of the reconstructed experts next to the
//! experts' own).

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use drivestack_pdm::evaluate::{evaluate, summary_table, BaselinePlanner, PlanInput, ScenePlanner, SceneSet};
use drivestack_pdm::{PdmError, V2Options};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::Trajectory;
use drivestack_tokenizer::data::expert_trajectories;
use drivestack_tokenizer::eval::reconstruction_stats;
use drivestack_tokenizer::storage::FitInfo;
use drivestack_tokenizer::{fit, Codebook, FitConfig, ScaleBinning, ShapeDesign, StoredCodebook, Vocabulary};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Debug, Subcommand)]
pub enum TokenizerCommand {
    /// Fit an action codebook (S = 4 segments × (scale, code)) on a dataset split; deterministic for a seed.
    Fit(FitArgs),
    /// Reconstruction error of a codebook on a dataset split: ADE / FDE of decode(encode(expert)) and the
    /// EPDMS of the reconstructed experts next to the experts' own.
    Eval(EvalArgs),
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Dataset directory (written by `drivestack generate`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output codebook directory (codebook.json + codebook.safetensors; replaced atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of scale tokens (N).
    #[arg(long, default_value_t = FitConfig::default().scales)]
    pub scales: usize,
    /// Number of code tokens (K).
    #[arg(long, default_value_t = FitConfig::default().codes)]
    pub codes: usize,
    /// Seed of the clustering.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Shape design: kmeans or kdisk.
    #[arg(long, default_value = "kmeans")]
    pub design: ShapeDesign,
    /// Scale levels: quantile, log or linear.
    #[arg(long, default_value = "quantile")]
    pub binning: ScaleBinning,
    /// Split to fit on.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// First action token id (the base tokenizer's length; Qwen3-VL by default).
    #[arg(long, default_value_t = drivestack_tokenizer::vocab::QWEN3_VL_BASE_VOCAB)]
    pub base_vocab: u32,
    /// Id of the end token in the base vocabulary (Qwen3-VL's <|im_end|> by default).
    #[arg(long, default_value_t = drivestack_tokenizer::vocab::QWEN3_VL_IM_END)]
    pub end_id: u32,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Codebook directory (written by `drivestack tokenizer fit`).
    #[arg(long)]
    pub codebook: PathBuf,
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split to evaluate.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Skip the scorer (ADE / FDE only; pdms_* are null).
    #[arg(long)]
    pub no_pdms: bool,
    /// Print one JSON object (keys ade, fde, pdms_expert, pdms_reconstructed, scenes, …).
    #[arg(long)]
    pub json: bool,
}

/// Runs a `tokenizer` verb.
pub fn run(command: &TokenizerCommand) -> Result<ExitCode> {
    match command {
        TokenizerCommand::Fit(a) => fit_cmd(a),
        TokenizerCommand::Eval(a) => eval_cmd(a),
    }
}

fn open(dir: &Path) -> Result<Dataset> {
    Dataset::open(dir).with_context(|| format!("opening the dataset in {}", dir.display()))
}

fn fit_cmd(a: &FitArgs) -> Result<ExitCode> {
    let ds = open(&a.dataset)?;
    let trajs: Vec<Trajectory> = expert_trajectories(&ds, Some(&a.split))
        .with_context(|| format!("reading split {:?}", a.split))?
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    if trajs.is_empty() {
        bail!("split {:?} of {} has no scene", a.split, a.dataset.display());
    }
    let cfg = FitConfig {
        design: a.design,
        binning: a.binning,
        scales: a.scales,
        codes: a.codes,
        seed: a.seed,
        ..FitConfig::default()
    };
    let (codebook, report) = fit(&trajs, &cfg).context("fitting the codebook")?;
    let train = reconstruction_stats(&codebook, &trajs)?;
    let m = ds.manifest();
    let data =
        serde_json::json!({ "dataset_seed": m.seed, "scenes": trajs.len(), "generator": m.generator.get("generator") });
    let vocabulary = Vocabulary {
        base: a.base_vocab,
        end_id: a.end_id,
        scales: codebook.num_scales() as u32,
        codes: codebook.num_codes() as u32,
    };
    let stored = StoredCodebook {
        codebook,
        vocabulary,
        fit: Some(FitInfo {
            config: cfg,
            report: report.clone(),
            split: Some(a.split.clone()),
            data: Some(data.to_string()),
        }),
    };
    drivestack_tokenizer::save(&a.out, &stored).with_context(|| format!("writing {}", a.out.display()))?;
    if a.json {
        let out = serde_json::json!({
            "out": a.out, "report": report, "train_ade": train.ade, "train_fde": train.fde,
            "vocabulary": vocabulary,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "fitted {} scales × {} codes on {} trajectories ({} segments, {} moving) → {}",
            report.scales,
            report.codes,
            report.trajectories,
            report.segments,
            report.moving_segments,
            a.out.display()
        );
        println!("train reconstruction: ADE {:.4} m, FDE {:.4} m", train.ade, train.fde);
        println!(
            "token ids {}..{} (scales {:?}, codes {:?}), end id {}",
            vocabulary.base,
            vocabulary.len(),
            vocabulary.scale_ids(),
            vocabulary.code_ids(),
            vocabulary.end_id
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The `--json` object of `tokenizer eval`.
#[derive(Debug, Serialize)]
struct EvalSummary {
    scenes: usize,
    ade: f64,
    fde: f64,
    ade_p95: f64,
    fde_max: f64,
    heading_error: f64,
    /// Mean EPDMS (NAVSIM v2, human filter on) of the experts; null when not scored.
    pdms_expert: Option<f64>,
    /// Mean EPDMS of the reconstructed experts over the same scenes.
    pdms_reconstructed: Option<f64>,
    /// Which score the pdms_* keys hold.
    pdm_metric: &'static str,
    /// Scenes scored (those whose metric cache could be built).
    pdms_scenes: usize,
    /// Scenes whose metric cache or scoring failed (skipped from the pdms_* means).
    pdms_failed: usize,
    pdms_note: Option<String>,
}

fn eval_cmd(a: &EvalArgs) -> Result<ExitCode> {
    let stored = drivestack_tokenizer::load(&a.codebook)
        .with_context(|| format!("reading the codebook in {}", a.codebook.display()))?;
    let ds = open(&a.dataset)?;
    let trajs: Vec<Trajectory> = expert_trajectories(&ds, Some(&a.split))
        .with_context(|| format!("reading split {:?}", a.split))?
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let stats = reconstruction_stats(&stored.codebook, &trajs)?;
    let (pdms_expert, pdms_reconstructed, pdms_scenes, pdms_failed, note, table) = if a.no_pdms {
        (None, None, 0, 0, Some("scoring skipped (--no-pdms)".to_string()), None)
    } else {
        let p = pdms(&ds, &a.split, &stored.codebook)?;
        let note = p.first_error.map(|e| format!("{} scenes not scored, first error: {e}", p.failed));
        (p.expert, p.reconstructed, p.scored, p.failed, note, Some(p.table))
    };
    let s = EvalSummary {
        scenes: stats.trajectories,
        ade: stats.ade,
        fde: stats.fde,
        ade_p95: stats.ade_p95,
        fde_max: stats.fde_max,
        heading_error: stats.heading_error,
        pdms_expert,
        pdms_reconstructed,
        pdm_metric: "epdms_v2_human_filter",
        pdms_scenes,
        pdms_failed,
        pdms_note: note,
    };
    if a.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "{} scenes of split {:?}: ADE {:.4} m, FDE {:.4} m (ADE p95 {:.4} m, FDE max {:.3} m, heading {:.4} rad)",
            s.scenes, a.split, s.ade, s.fde, s.ade_p95, s.fde_max, s.heading_error
        );
        match (s.pdms_expert, s.pdms_reconstructed) {
            (Some(e), Some(r)) => println!(
                "EPDMS (v2) over {} scenes: expert {:.2}, reconstructed {:.2} (difference {:+.2} points)",
                s.pdms_scenes,
                100.0 * e,
                100.0 * r,
                100.0 * (r - e)
            ),
            _ => println!("EPDMS: not computed"),
        }
        if let Some(t) = &table {
            print!("{t}");
        }
        if let Some(n) = &s.pdms_note {
            println!("note: {n}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

struct PdmsSummary {
    expert: Option<f64>,
    reconstructed: Option<f64>,
    scored: usize,
    failed: usize,
    first_error: Option<String>,
    /// The sub-score table of the expert and its reconstruction (which terms the codebook costs, e.g. EC).
    table: String,
}

/// The expert's plan after a round trip through the codebook (encode, then decode). Like the expert it reads
/// the logged future, so it is privileged: it requires the scene, and measures the codebook, not a planner.
struct Reconstructed<'a>(&'a Codebook);

impl ScenePlanner for Reconstructed<'_> {
    fn name(&self) -> String {
        "reconstructed".to_string()
    }

    fn requires_scene(&self) -> bool {
        true
    }

    fn plan(&self, input: &PlanInput<'_>) -> Result<Vec<[f64; 3]>, PdmError> {
        let rec = self
            .0
            .reconstruct(&input.full_scene()?.future_trajectory())
            .map_err(|e| PdmError::planner(self.name(), e))?;
        Ok(rec.poses.iter().map(|p| [p.x, p.y, p.heading]).collect())
    }
}

/// EPDMS of the expert and of its reconstruction on every scene of `split` whose metric cache can be built,
/// over the scenes where both are scored.
fn pdms(ds: &Dataset, split: &str, cb: &Codebook) -> Result<PdmsSummary> {
    let set = SceneSet::load(ds, Some(split)).map_err(|e| anyhow!("{e}"))?;
    let rec = Reconstructed(cb);
    let scores = evaluate(&set, &[&BaselinePlanner::Expert, &rec], V2Options::default(), &|| ());
    let (expert, reconstructed) = (&scores[0].rows, &scores[1].rows);
    let ok: Vec<(f64, f64)> = expert
        .iter()
        .zip(reconstructed)
        .filter_map(|(e, r)| Some((e.v2.as_ref()?.epdms, r.v2.as_ref()?.epdms)))
        .collect();
    let failed = expert.len() - ok.len();
    let first_error = expert.iter().zip(reconstructed).find_map(|(e, r)| e.error.clone().or_else(|| r.error.clone()));
    let mean = |f: fn(&(f64, f64)) -> f64| (!ok.is_empty()).then(|| ok.iter().map(f).sum::<f64>() / ok.len() as f64);
    let (se, sr) = (scores[0].summary(), scores[1].summary());
    let table = summary_table(&[("expert", &se), ("reconstructed", &sr)]);
    Ok(PdmsSummary {
        expert: mean(|x| x.0),
        reconstructed: mean(|x| x.1),
        scored: ok.len(),
        failed,
        first_error,
        table,
    })
}
