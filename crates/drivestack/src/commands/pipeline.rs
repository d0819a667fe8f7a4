//! `drivestack demo`'s training pipeline (DriveStack-VLA end to end): stage 1 (SFT with Render-Teacher
//! Alignment, paper §3.3; it fits the action codebook on the train split first), stage 2 (GRPO, §3.4) from it,
//! stage 3 (the self-critic, §3.5) for the stage-2 actor, then every stage and the baselines evaluated on the
//! test split and a report written (`report.html`, `report.md`).
//!
//! One overall deadline covers the whole demo: each training stage's budget is its share of the time left when
//! it starts (world, evaluations and report are counted as fixed costs: the shares keep room for them). Each
//! stage runs the same command a user would type (printed), in its own run directory, so a second `demo` on the
//! same directory resumes the stage that was cut and skips the finished ones; `pipeline.json` (versioned,
//! written atomically) records the settings, each stage's budget, wall time and whether it finished.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use drivestack_pdm::evaluate::{SceneSet, Summary, SUMMARY_COLUMNS};
use drivestack_pdm::V2Options;
use drivestack_scene::dataset::{atomic_write, Dataset};
use drivestack_scene::Scene;
use drivestack_train::eval::{evaluate_checkpoint, progress_steps, EvalInputs, EvalReport, ACTOR_NAME};
use drivestack_train::planner::{CriticPlanner, PlannerConfig};
use serde::{Deserialize, Serialize};

use crate::cli::DemoArgs;
use crate::commands::demo::{world_stage, WorldOutputs};
use crate::commands::score::progress_bar;
use crate::plot::{line_chart, Chart, Series};
use crate::report::{Block, Report, Section};

/// `format` of `pipeline.json`.
pub const PIPELINE_FORMAT: &str = "drivestack-demo";
/// Its version.
pub const PIPELINE_VERSION: u32 = 1;

/// Shares of the time left that the stages get when they start, in order, and what the evaluations and the
/// report keep. Stage 3's share bounds its candidate planning (its heads train 10 epochs in seconds). Measured on
/// the default (16 logs, `small`, two cores): world 20 s, the four evaluations and the report 66 s on 106 test
/// scenes (with 0.06 here the demo overran its 15 minutes by 25 s); the stratified test split has 66.
pub const SHARES: [(&str, f64); 4] = [("stage1", 0.62), ("stage2", 0.20), ("stage3", 0.06), ("evaluation", 0.10)];
/// Seconds a training command spends outside its optimisation budget (loading, rendering its samples, the final
/// checkpoint, for stage 3 the heads' 10 epochs), taken off its budget: measured on the default as 34 s for
/// stage 1, 21 s for stage 2 and 9 s for stage 3, rounded up.
const STAGE_OVERHEAD_S: [(&str, f64); 3] = [("stage1", 35.0), ("stage2", 25.0), ("stage3", 12.0)];
/// The smallest stage budget (minutes).
const MIN_BUDGET_MIN: f64 = 0.1;

/// A critic.csv record: token, chosen candidate, refined.
type ChoiceRow = (String, usize, bool);

/// A kind of choice the report shows and its test.
type ChoiceKind = (&'static str, fn(&ChoiceRow) -> bool);

/// One stage's record.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StageRecord {
    /// The command it runs (as typed), fixed at its first start so a resumed run continues the same run.
    pub command: Vec<String>,
    /// Its budget in minutes (training stages).
    pub budget_minutes: Option<f64>,
    /// Wall seconds over all runs of the demo.
    pub wall_s: f64,
    /// Whether it finished.
    pub done: bool,
    /// Why it failed, for a stage the demo goes on without (stage 3; retried by the next run).
    #[serde(default)]
    pub failed: Option<String>,
    /// When its running attempt started (seconds since the Unix epoch); left set by an attempt that was killed,
    /// whose time the next run adds to `wall_s`.
    #[serde(default)]
    pub attempt_started: Option<f64>,
}

/// `pipeline.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PipelineState {
    format: String,
    version: u32,
    /// World seed.
    pub seed: u64,
    /// World logs.
    pub logs: usize,
    /// Actor preset.
    pub preset: String,
    /// The overall deadline (minutes).
    pub minutes: f64,
    /// Fixed steps per stage instead of the deadline's shares.
    pub steps: Option<u64>,
    /// Stages by name: `world`, `stage1`, `stage2`, `stage3`, `evaluation`.
    pub stages: BTreeMap<String, StageRecord>,
    /// The world stage's outputs.
    pub world: Option<WorldOutputs>,
}

impl PipelineState {
    fn new(args: &DemoArgs) -> Self {
        PipelineState {
            format: PIPELINE_FORMAT.into(),
            version: PIPELINE_VERSION,
            seed: args.seed,
            logs: args.logs,
            preset: args.preset.clone(),
            minutes: args.minutes,
            steps: args.steps,
            stages: BTreeMap::new(),
            world: None,
        }
    }

    /// The state in `dir` (a new one when there is none); settings that differ from `args` are an error naming
    /// them.
    fn open(dir: &Path, args: &DemoArgs) -> Result<Self> {
        let path = dir.join("pipeline.json");
        if !path.exists() {
            return Ok(Self::new(args));
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let s: PipelineState = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a demo pipeline state (use --force to start over)", path.display()))?;
        if s.format != PIPELINE_FORMAT || s.version != PIPELINE_VERSION {
            bail!(
                "{}: format {} version {}, expected {PIPELINE_FORMAT} version {PIPELINE_VERSION} (use --force)",
                path.display(),
                s.format,
                s.version
            );
        }
        let differ: Vec<String> = [
            ("--seed", s.seed.to_string(), args.seed.to_string()),
            ("--logs", s.logs.to_string(), args.logs.to_string()),
            ("--preset", s.preset.clone(), args.preset.clone()),
            ("--minutes", s.minutes.to_string(), args.minutes.to_string()),
            ("--steps", format!("{:?}", s.steps), format!("{:?}", args.steps)),
        ]
        .into_iter()
        .filter(|(_, a, b)| a != b)
        .map(|(k, a, b)| format!("{k} {a} (stored) against {b}"))
        .collect();
        if !differ.is_empty() {
            bail!(
                "{} holds a demo with other settings: {}; resume with the stored ones, or start over with --force",
                dir.display(),
                differ.join(", ")
            );
        }
        Ok(s)
    }

    fn save(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        atomic_write(&dir.join("pipeline.json"), text.as_bytes())?;
        Ok(())
    }

    fn spent_s(&self) -> f64 {
        self.stages.values().map(|r| r.wall_s).sum()
    }

    fn done(&self, stage: &str) -> bool {
        self.stages.get(stage).is_some_and(|r| r.done)
    }
}

/// Seconds since the Unix epoch.
fn now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// The wall time of a killed attempt of the stage running in `run` that started at `started`: until the last
/// write under the run directory (its metrics grow every step), 0 when nothing was written.
fn killed_attempt_s(run: &Path, started: f64) -> f64 {
    let last = [run.join("metrics.jsonl"), run.join("checkpoints/latest"), run.to_path_buf()]
        .iter()
        .filter_map(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
        .filter_map(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_secs_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    (last - started).max(0.0)
}

/// The budget (minutes) of `stage` when `left_s` seconds are left: its share of them among the shares of the
/// stages still to run, less the command's overhead.
///
/// # Panics
/// When `stage` is not one of [`SHARES`]' training stages (a programming error).
pub fn stage_budget(stage: &str, left_s: f64) -> f64 {
    let at = SHARES.iter().position(|(s, _)| *s == stage).expect("a stage with a share");
    let overhead = STAGE_OVERHEAD_S.iter().find(|(s, _)| *s == stage).map_or(0.0, |(_, o)| *o);
    let rest: f64 = SHARES[at..].iter().map(|(_, w)| w).sum();
    // A stage's own overhead comes out of its share.
    let share = SHARES[at].1 / rest;
    ((left_s * share - overhead) / 60.0).max(MIN_BUDGET_MIN)
}

/// Runs `argv` (without the program name) as the command line would.
fn run_command(argv: &[String]) -> Result<()> {
    let cli = crate::cli::Cli::try_parse_from(std::iter::once("drivestack".to_string()).chain(argv.iter().cloned()))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let code = crate::commands::run(cli.command)?;
    if code != std::process::ExitCode::SUCCESS {
        bail!("`drivestack {}` failed", argv.join(" "));
    }
    Ok(())
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}

/// One row of the results table.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ResultRow {
    /// What planned.
    pub name: String,
    /// NC, DAC, DDC, TLC, EP, TTC, LK, HC, EC, EPDMS (means over the scored scenes; NaN-free: absent is null).
    pub scores: BTreeMap<String, Option<f64>>,
    /// PDMS (NAVSIM v1) where the scenes allow it.
    pub pdms: Option<f64>,
    /// Scenes scored.
    pub scenes: usize,
}

impl ResultRow {
    fn of(name: &str, s: &Summary) -> Self {
        let finite = |x: f64| x.is_finite().then_some(x);
        let scores =
            SUMMARY_COLUMNS.iter().zip(s.means.columns()).map(|(k, v)| ((*k).to_string(), finite(v))).collect();
        ResultRow { name: name.to_string(), scores, pdms: s.pdms_v1, scenes: s.scored }
    }
}

/// `results.json`: the table (each stage's own evaluation files are in `eval_stage*/`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Results {
    /// Rows in the report's order.
    pub rows: Vec<ResultRow>,
    /// The test split's scenes.
    pub scenes: usize,
}

/// The demo directory's layout.
struct Layout {
    dir: PathBuf,
    dataset: PathBuf,
    stage1: PathBuf,
    stage2: PathBuf,
    stage3: PathBuf,
}

impl Layout {
    fn new(dir: &Path) -> Self {
        Layout {
            dir: dir.to_path_buf(),
            dataset: dir.join("dataset"),
            stage1: dir.join("stage1"),
            stage2: dir.join("stage2"),
            stage3: dir.join("stage3"),
        }
    }
}

impl Layout {
    /// The run directory of training stage `name`.
    fn run(&self, name: &str) -> &Path {
        match name {
            "stage1" => &self.stage1,
            "stage2" => &self.stage2,
            _ => &self.stage3,
        }
    }
}

/// The command line of training stage `name` for a budget of `minutes` (or the demo's fixed `--steps`): stage 1
/// on the dataset, stage 2 from stage 1, stage 3 for stage 2's actor (its minutes bound the candidate planning;
/// with fixed steps it plans every 4th training scene instead).
fn stage_command(name: &str, l: &Layout, args: &DemoArgs, minutes: f64) -> Vec<String> {
    let (ds, s1, s2, s3) = (path_str(&l.dataset), path_str(&l.stage1), path_str(&l.stage2), path_str(&l.stage3));
    let mut c: Vec<String> = match name {
        "stage1" => vec!["train", "sft", "--dataset", &ds, "--out", &s1, "--preset", &args.preset],
        "stage2" => vec!["train", "rft", "--init", &s1, "--dataset", &ds, "--out", &s2],
        _ => vec!["train", "critic", "--actor", &s2, "--dataset", &ds, "--out", &s3],
    }
    .into_iter()
    .map(String::from)
    .collect();
    let m = format!("{minutes:.2}");
    match (args.steps, name) {
        (Some(n), "stage3") => c.extend(["--steps".into(), n.to_string(), "--stride".into(), "4".into()]),
        (Some(n), _) => c.extend(["--steps".into(), n.to_string()]),
        (None, "stage3") => c.extend(["--data-minutes".into(), m]),
        (None, _) => c.extend(["--minutes".into(), m]),
    }
    c.extend(["--seed".into(), args.seed.to_string()]);
    c
}

/// Runs the whole demo (see the module doc).
pub fn run(args: &DemoArgs) -> Result<()> {
    if args.force {
        crate::commands::demo::remove_demo_dir(&args.out)?;
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    // Absolute paths in the stored commands: a resumed demo run from another directory continues the same runs.
    let dir = std::fs::canonicalize(&args.out).with_context(|| format!("resolving {}", args.out.display()))?;
    let l = Layout::new(&dir);
    let mut state = PipelineState::open(&l.dir, args)?;
    let resumed = !state.stages.is_empty();
    if resumed {
        println!("resuming the demo in {} ({:.1} min spent before)", l.dir.display(), state.spent_s() / 60.0);
    }
    println!(
        "DriveStack-VLA demo: world, stage 1, stage 2, stage 3, evaluation and report within {} minutes ({} threads)",
        args.minutes,
        rayon::current_num_threads()
    );

    // 1. The world.
    if !state.done("world") || !l.dataset.join("manifest.json").is_file() {
        println!("[1/6] the world");
        let t = Instant::now();
        let out = world_stage(args, &l.dir)?;
        state.world = Some(out);
        let rec = state.stages.entry("world".into()).or_default();
        rec.wall_s += t.elapsed().as_secs_f64();
        rec.done = true;
        state.save(&l.dir)?;
    } else {
        println!("[1/6] the world: done ({})", l.dataset.display());
    }
    let world = state.world.clone().unwrap_or_default();
    if world.test_scenes == 0 {
        bail!("the demo world's test split has no scenes (--logs {}): at least 3 logs give one", args.logs);
    }

    // 2–4. The three stages, each the command a user would type.
    let stages = [
        ("stage1", "[2/6] stage 1: SFT with Render-Teacher Alignment (fits the action codebook first)"),
        ("stage2", "[3/6] stage 2: GRPO from stage 1 (reward: the scorer's sub-scores and the format)"),
        ("stage3", "[4/6] stage 3: the self-critic for the stage-2 actor (candidates, score head, refinement head)"),
    ];
    for (name, title) in &stages {
        if state.done(name) {
            println!("{title}: done");
            continue;
        }
        let run_dir = l.run(name);
        let rec = state.stages.entry((*name).into()).or_default();
        // An attempt that was killed: its time counts against the deadline.
        if let Some(started) = rec.attempt_started.take() {
            rec.wall_s += killed_attempt_s(run_dir, started);
        }
        let left_s = 60.0 * args.minutes - state.spent_s();
        let rec = state.stages.entry((*name).into()).or_default();
        if rec.command.is_empty() {
            let budget = stage_budget(name, left_s);
            rec.budget_minutes = args.steps.is_none().then_some(budget);
            rec.command = stage_command(name, &l, args, budget);
        }
        match rec.budget_minutes {
            Some(m) => println!("{title}: {m:.1} min"),
            None => println!("{title}: {} steps", args.steps.unwrap_or(0)),
        }
        println!("      drivestack {}", rec.command.join(" "));
        let argv = rec.command.clone();
        rec.attempt_started = Some(now_s());
        state.save(&l.dir)?;
        let t = Instant::now();
        let outcome = run_command(&argv);
        let rec = state.stages.entry((*name).into()).or_default();
        rec.wall_s += t.elapsed().as_secs_f64();
        rec.attempt_started = None;
        rec.done = outcome.is_ok();
        rec.failed = outcome.as_ref().err().map(|e| format!("{e:#}"));
        state.save(&l.dir)?;
        // Stage 3 may find no observation with a clear best-to-worst gap (an actor that samples one plan): the
        // demo goes on without it, says so, and the next run tries it again (its candidate data is kept).
        if let (Err(e), "stage3") = (&outcome, *name) {
            println!("      stage 3 did not train: {e:#}; the demo goes on without it");
            continue;
        }
        outcome.with_context(|| format!("{name} of the demo (re-run the demo to resume it)"))?;
    }

    // 5. Evaluation of every stage on the test split.
    let dataset = Dataset::open(&l.dataset)?;
    let set = SceneSet::load(&dataset, Some("test")).map_err(anyhow::Error::msg)?;
    let train = crate::commands::train::knn_scenes(&dataset)?;
    let results_path = l.dir.join("results.json");
    let results = if state.done("evaluation") && results_path.is_file() {
        println!("[5/6] evaluation: done");
        let text = std::fs::read_to_string(&results_path)?;
        serde_json::from_str(&text).with_context(|| format!("{}: not demo results", results_path.display()))?
    } else {
        println!("[5/6] evaluation of every stage and the baselines on the test split ({} scenes)", set.scenes.len());
        let t = Instant::now();
        let results = evaluate_all(&l, &dataset, &set, &train)?;
        let text = serde_json::to_string_pretty(&results)?;
        atomic_write(&results_path, text.as_bytes())?;
        let rec = state.stages.entry("evaluation".into()).or_default();
        rec.wall_s += t.elapsed().as_secs_f64();
        rec.done = true;
        state.save(&l.dir)?;
        results
    };
    print_results(&results);

    // 6. The report.
    println!("[6/6] the report");
    let t = Instant::now();
    let report = build_report(args, &l, &state, &world, &results, &dataset, &set)?;
    atomic_write(&l.dir.join("report.html"), report.html().as_bytes())?;
    atomic_write(&l.dir.join("report.md"), report.markdown().as_bytes())?;
    let rec = state.stages.entry("report".into()).or_default();
    rec.wall_s += t.elapsed().as_secs_f64();
    rec.done = true;
    state.save(&l.dir)?;
    println!(
        "done: {:.1} min in all{}; report: {} (and report.md)",
        state.spent_s() / 60.0,
        if resumed { " over the runs of this directory" } else { "" },
        l.dir.join("report.html").display()
    );
    Ok(())
}

/// The planner names of the table, in order (the baselines come from the stage-1 evaluation).
const STAGE1: &str = "Stage 1 (SFT + RTA), greedy";
const STAGE2: &str = "Stage 2 (GRPO), greedy";
const STAGE3_GREEDY: &str = "Stage 3: greedy (the stage-2 actor it serves)";
const STAGE3_BEST: &str = "Stage 3: critic's best of K = 4";
const STAGE3_REFINED: &str = "Stage 3: critic's best of K = 4, with refinement";
const ORACLE: &str = "best of K = 4 by the true score (oracle)";

fn evaluate_all(l: &Layout, dataset: &Dataset, set: &SceneSet, train: &[Scene]) -> Result<Results> {
    let opts = V2Options::default();
    let knn = drivestack_pdm::baselines::EgoKnn::DEFAULT_K;
    let inputs = |planner: PlannerConfig| EvalInputs {
        set,
        train,
        world_seed: dataset.manifest().seed,
        images: Some(dataset.dir()),
        planner,
    };
    let eval = |ck: &Path, out: &str, planner: PlannerConfig, critic: bool| -> Result<EvalReport> {
        let bar = progress_bar(progress_steps(set.scenes.len(), critic, critic), "      evaluating");
        bar.set_message(format!("      {out}"));
        let r = evaluate_checkpoint(ck, &inputs(planner), knn, opts, None, &|| bar.inc(1))
            .with_context(|| format!("evaluating {}", ck.display()))?;
        bar.finish_and_clear();
        r.write(&l.dir.join(out))?;
        Ok(r)
    };
    let s1 = eval(&l.stage1, "eval_stage1", PlannerConfig::default(), false)?;
    let s2 = eval(&l.stage2, "eval_stage2", PlannerConfig::default(), false)?;
    let mut rows = Vec::new();
    for (p, s) in s1.scores.iter().zip(&s1.summaries).skip(1) {
        rows.push(ResultRow::of(&p.planner, s));
    }
    rows.push(ResultRow::of(STAGE1, s1.actor()));
    rows.push(ResultRow::of(STAGE2, s2.actor()));
    if drivestack_train::planner::is_critic_run(&l.stage3) {
        let no_refine = PlannerConfig { refine: false, ..Default::default() };
        let best = eval(&l.stage3, "eval_stage3_no_refine", no_refine, true)?;
        let refined = eval(&l.stage3, "eval_stage3", PlannerConfig::default(), true)?;
        // The critic evaluation's greedy row: the served actor's own plan, next to the critic's choice.
        if let Some((_, g)) = best.scores.iter().zip(&best.summaries).find(|(p, _)| p.planner == ACTOR_NAME) {
            rows.push(ResultRow::of(STAGE3_GREEDY, g));
        }
        rows.push(ResultRow::of(STAGE3_BEST, best.actor()));
        rows.push(ResultRow::of(STAGE3_REFINED, refined.actor()));
        if let Some(c) = &refined.candidates {
            rows.push(ResultRow::of(ORACLE, &c.best_of_k_summary));
        }
    }
    Ok(Results { rows, scenes: set.scenes.len() })
}

/// A score as a percentage cell.
fn pct(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |v| format!("{:.1}", 100.0 * v))
}

/// The results table: header and rows, scores in percent.
fn table(results: &Results) -> (Vec<String>, Vec<Vec<String>>) {
    let mut header = vec!["Method".to_string()];
    header.extend(SUMMARY_COLUMNS.iter().map(|c| (*c).to_string()));
    header.push("PDMS".into());
    let rows = results
        .rows
        .iter()
        .map(|r| {
            let mut row = vec![r.name.clone()];
            row.extend(SUMMARY_COLUMNS.iter().map(|c| pct(r.scores.get(*c).copied().flatten())));
            row.push(pct(r.pdms));
            row
        })
        .collect();
    (header, rows)
}

fn print_results(results: &Results) {
    let (header, rows) = table(results);
    let width = rows.iter().map(|r| r[0].chars().count()).max().unwrap_or(6).max(6);
    print!("      {:<width$}", header[0]);
    for h in &header[1..] {
        print!(" {h:>6}");
    }
    println!();
    for r in rows {
        print!("      {:<width$}", r[0]);
        for c in &r[1..] {
            print!(" {c:>6}");
        }
        println!();
    }
}

/// The values of `key` (a number, or an object's `mean`) per step of a run's `metrics.jsonl`.
fn metric_series(run: &Path, keys: &[&str]) -> Vec<Series> {
    let text = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap_or_default();
    let lines: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    keys.iter()
        .map(|k| {
            let points = lines
                .iter()
                .filter_map(|m| {
                    let step = m["step"].as_f64()?;
                    let v = m[*k].as_f64().or_else(|| m[*k]["mean"].as_f64())?;
                    Some((step, v))
                })
                .collect();
            Series { name: (*k).to_string(), points }
        })
        .collect()
}

/// The training curves, one SVG per group: (file, caption).
fn curves(l: &Layout) -> Vec<(String, String)> {
    let groups: [(&Path, &str, &str, &[&str], bool); 5] = [
        (
            &l.stage1,
            "curve_stage1_loss.svg",
            "Stage 1: L_SFT and its cross-entropies (real and masked pass)",
            &["loss", "ce_r", "ce_m"],
            false,
        ),
        (
            &l.stage1,
            "curve_stage1_rta.svg",
            "Stage 1: Render-Teacher Alignment terms L_mask and L_attn, and the camera tokens' spread over the \
             batch's images, raw and of their directions (log scale; a spread near 0: the camera tokens no longer \
             depend on the image)",
            &["l_mask", "l_attn", "cam_spread", "cam_spread_unit"],
            true,
        ),
        (
            &l.stage2,
            "curve_stage2_reward.svg",
            "Stage 2: group reward, driving reward and PDMS of the sampled candidates",
            &["reward", "driving", "pdms"],
            false,
        ),
        (&l.stage2, "curve_stage2_kl.svg", "Stage 2: KL to the stage-1 reference (k3 estimate)", &["kl"], false),
        (
            &l.stage3,
            "curve_stage3.svg",
            "Stage 3: score-head and refinement-head losses, top-1 of the score head",
            &["score_loss", "refine_loss", "top1"],
            false,
        ),
    ];
    let mut out = Vec::new();
    for (run, file, caption, keys, log_y) in groups {
        let series = metric_series(run, keys);
        let steps = series.iter().map(|s| s.points.len()).max().unwrap_or(0);
        let chart = Chart { title: caption, x_label: "step", log_y, smooth: (steps / 40).max(1) };
        match line_chart(&l.dir.join(file), &chart, &series) {
            Ok(()) => {
                let how = match chart.smooth {
                    1 => "per step".to_string(),
                    n => format!("moving average over {n} steps"),
                };
                out.push((file.to_string(), format!("{caption}; {how}")));
            }
            Err(e) => println!("      no curve {file}: {e:#}"),
        }
    }
    out
}

/// Candidate pictures of up to three test scenes: one where the critic took a sampled candidate, one it refined,
/// one where it kept the greedy plan (as available), from `eval_stage3/critic.csv`.
fn candidate_pictures(l: &Layout, dataset: &Dataset, set: &SceneSet) -> Result<Vec<(String, String)>> {
    let csv = std::fs::read_to_string(l.dir.join("eval_stage3/critic.csv")).unwrap_or_default();
    let records: Vec<ChoiceRow> = csv
        .lines()
        .skip(1)
        .filter_map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            Some((f.first()?.to_string(), f.get(2)?.parse().ok()?, f.get(3)? == &"true"))
        })
        .collect();
    let mut picked: Vec<(&str, &str)> = Vec::new();
    let kinds: [ChoiceKind; 3] = [
        ("took a sampled candidate", |r| r.1 > 0 && !r.2),
        ("refined its choice", |r| r.2),
        ("kept the greedy plan", |r| r.1 == 0 && !r.2),
    ];
    for (what, test) in kinds {
        if let Some(r) = records.iter().find(|r| test(r) && !picked.iter().any(|(t, _)| *t == r.0)) {
            picked.push((r.0.as_str(), what));
        }
    }
    if picked.is_empty() {
        return Ok(Vec::new());
    }
    let planner = CriticPlanner::load(&l.stage3, PlannerConfig::default())?;
    let mut out = Vec::new();
    for (i, (token, what)) in picked.into_iter().enumerate() {
        let Some(scene) = set.scenes.iter().find(|s| s.token == token) else { continue };
        let Some(map) = set.maps.get(&scene.map_name) else { continue };
        // The seed eval used for this scene (its index mixed in), so the picture shows the evaluated plan.
        let index = set.scenes.iter().position(|s| s.token == token).unwrap_or(0);
        let seed = drivestack_train::eval::scene_seed(0, index);
        let Some(ex) = crate::commands::plan::explain(&planner, dataset, scene, map, seed)? else { continue };
        // Index 0 is the greedy plan only when it decodes.
        let what = if ex.choice.greedy_decodes { what } else { "chose among sampled candidates (no greedy plan)" };
        let file = format!("candidates_{i}_{token}.png");
        drivestack_raster::save_png(l.dir.join(&file), &crate::commands::plan::picture(&ex, scene, map))?;
        let scores: Vec<String> =
            ex.rows.iter().map(|r| format!("{}: ŝ {:.2}, PDMS {:.2}", r.index, r.predicted, r.pdms)).collect();
        out.push((
            file,
            format!(
                "Scene {token}: the critic {what} (candidate {}{}); driven plan PDMS {:.2}, EPDMS {:.2}. Candidates \
                 (coloured by true PDMS): {}",
                ex.choice.choice.index(),
                if ex.choice.refined { ", refined" } else { "" },
                ex.pdms,
                ex.epdms,
                scores.join("; ")
            ),
        ));
    }
    Ok(out)
}

/// Attention maps of the stage-1 actor over the front camera, teacher and photo side by side, for up to two
/// test scenes (those with perception situations first).
fn attention_pictures(l: &Layout, preset: &str, dataset: &Dataset, set: &SceneSet) -> Result<Vec<(String, String)>> {
    use drivestack_model::actor::checkpoint::load_tokenizer;
    let ck = drivestack_train::eval::resolve_checkpoint(&l.stage1)?;
    let actor_dir = ck.join(drivestack_train::run::ACTOR_DIR);
    let actor = drivestack_model::actor::Actor::load_dir(&actor_dir, &drivestack_model::cpu_device())?;
    let Some(tok) = load_tokenizer(&actor_dir)? else { return Ok(Vec::new()) };
    let codebook_dir = l.stage1.join(drivestack_train::run::CODEBOOK_DIR);
    let codebook = drivestack_tokenizer::ActionTokenizer::load(&codebook_dir)
        .with_context(|| format!("loading the codebook in {}", codebook_dir.display()))?;
    // The layers stage 1 aligned (`loss.attn_layers` of its config).
    let config = l.stage1.join(drivestack_train::run::CONFIG_FILE);
    let text = std::fs::read_to_string(&config).with_context(|| format!("reading {}", config.display()))?;
    let v: toml::Value = toml::from_str(&text).with_context(|| format!("{}: not TOML", config.display()))?;
    let layers: Vec<usize> = v
        .get("loss")
        .and_then(|l| l.get("attn_layers"))
        .and_then(|a| a.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_integer()).filter_map(|x| usize::try_from(x).ok()).collect())
        .unwrap_or_else(|| drivestack_train::SftConfig::for_preset(preset).loss.attn_layers);
    let src = drivestack_train::sample::SceneSource {
        scenes: &set.scenes,
        maps: &set.maps,
        world_seed: dataset.manifest().seed,
        images: Some(dataset.dir()),
    };
    let mut order: Vec<&Scene> = set.scenes.iter().filter(|s| !s.situations.is_empty()).collect();
    order.extend(set.scenes.iter().filter(|s| s.situations.is_empty()));
    let mut out = Vec::new();
    for scene in order {
        if out.len() == 2 {
            break;
        }
        let Some(pair) = drivestack_train::attention::camera_attention(&actor, &tok, &codebook, &src, scene, &layers)?
        else {
            continue;
        };
        let file = format!("attention_{}.png", scene.token);
        drivestack_raster::save_png(l.dir.join(&file), &pair.picture(0.6)?)?;
        let situations: Vec<&str> = scene.situations.iter().map(|s| s.name()).collect();
        out.push((
            file,
            format!(
                "Scene {} ({}): action-to-vision attention of the stage-1 actor in decoder layers {:?}, teacher \
                 render (left) and photo (right), {} × {} vision tokens",
                scene.token,
                if situations.is_empty() { "no situation tag".to_string() } else { situations.join(", ") },
                layers,
                pair.photo.grid_w,
                pair.photo.grid_h
            ),
        ));
    }
    Ok(out)
}

fn build_report(
    args: &DemoArgs,
    l: &Layout,
    state: &PipelineState,
    world: &WorldOutputs,
    results: &Results,
    dataset: &Dataset,
    set: &SceneSet,
) -> Result<Report> {
    let mut sections = Vec::new();
    let (logs, scenes, maps) = world.counts;
    let threads = rayon::current_num_threads();
    let mut timing = Vec::new();
    for name in ["world", "stage1", "stage2", "stage3", "evaluation", "report"] {
        if let Some(r) = state.stages.get(name) {
            let budget = r.budget_minutes.map_or_else(|| "-".into(), |m| format!("{m:.2}"));
            let command = if r.command.is_empty() { "-".into() } else { format!("drivestack {}", r.command.join(" ")) };
            timing.push(vec![name.to_string(), budget, format!("{:.1}", r.wall_s), command]);
        }
    }
    sections.push(Section {
        heading: "What ran".into(),
        blocks: vec![
            Block::Para(format!(
                "A synthetic world of {logs} logs ({scenes} scenes on {maps} maps, seed {}), the `{}` preset, stage 1 \
                 (SFT with Render-Teacher Alignment), stage 2 (GRPO) and stage 3 (the self-critic), each evaluated on \
                 the test split ({} scenes) beside the baselines, within a deadline of {} minutes on {threads} \
                 threads ({:.1} minutes spent). The planners never see a scene's future; the oracle row does, as the \
                 upper bound of choosing among the same candidates.",
                args.seed,
                args.preset,
                results.scenes,
                args.minutes,
                state.spent_s() / 60.0
            )),
            Block::Table {
                header: vec!["stage".into(), "budget (min)".into(), "wall (s)".into(), "command".into()],
                rows: timing,
            },
        ],
    });
    let (header, rows) = table(results);
    sections.push(Section {
        heading: "Results on the test split (NAVSIM v2 sub-scores and EPDMS, PDMS v1; percent)".into(),
        blocks: vec![
            Block::Table { header, rows },
            Block::Para(
                "One run of each stage on one world: single runs on about a hundred scenes move EPDMS by about \
                 ±0.015 from seed to seed, more on a smaller test split; the README has multi-seed measurements."
                    .into(),
            ),
        ],
    });
    let image_blocks = |v: Vec<(String, String)>| -> Vec<Block> {
        v.into_iter().map(|(src, caption)| Block::Image { src, caption }).collect()
    };
    sections.push(Section { heading: "Training curves".into(), blocks: image_blocks(curves(l)) });
    // Pictures are best-effort, as the curves are: one that cannot be drawn is named and left out.
    let cands = if drivestack_train::planner::is_critic_run(&l.stage3) {
        candidate_pictures(l, dataset, set).unwrap_or_else(|e| {
            println!("      no candidate pictures: {e:#}");
            Vec::new()
        })
    } else {
        Vec::new()
    };
    let mut blocks = vec![Block::Para(
        "Bird's-eye views of test scenes with the stage-3 planner's K = 4 candidates (coloured by their true PDMS, \
         labelled with the score head's ŝ) and the driven plan in blue."
            .into(),
    )];
    if let Some(why) = state.stages.get("stage3").and_then(|r| r.failed.as_ref()) {
        blocks.push(Block::Para(format!("Stage 3 did not train: {why}.")));
    }
    blocks.extend(image_blocks(cands));
    sections.push(Section { heading: "Candidates, the critic's choice and refinement".into(), blocks });
    sections.push(Section {
        heading: "Action-to-vision attention (stage 1, the paper's Fig. 4 style)".into(),
        blocks: image_blocks(attention_pictures(l, &args.preset, dataset, set).unwrap_or_else(|e| {
            println!("      no attention maps: {e:#}");
            Vec::new()
        })),
    });
    sections.push(Section { heading: "The world".into(), blocks: image_blocks(world.pictures.clone()) });
    let read = |p: PathBuf| std::fs::read_to_string(&p).unwrap_or_else(|_| format!("({} missing)", p.display()));
    sections
        .push(Section { heading: "Benchmark card".into(), blocks: vec![Block::Pre(read(l.dir.join("benchmark.md")))] });
    let mut configs = Vec::new();
    for (name, run) in [("stage 1", &l.stage1), ("stage 2", &l.stage2), ("stage 3", &l.stage3)] {
        let config = run.join(drivestack_train::run::CONFIG_FILE);
        configs.push(Block::Para(format!("{name}: {}", config.display())));
        configs.push(Block::Pre(read(config)));
    }
    sections.push(Section { heading: "Configuration".into(), blocks: configs });
    sections.push(Section {
        heading: "Dataset statistics".into(),
        blocks: vec![Block::Pre(read(l.dir.join("stats.txt")))],
    });
    Ok(Report { title: "DriveStack-VLA demo".into(), sections })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stage_gets_its_share_of_the_time_left_less_its_overhead() {
        // 885 s left at stage 1: 0.62 of the 0.98 of shares still to come (559.9 s), less its 35 s: 8.748 minutes.
        let b = stage_budget("stage1", 885.0);
        assert!((b - 8.7483).abs() < 1e-3, "{b}");
        // Stage 3 with 160 s left shares them with the evaluation only (0.06 against 0.10), less its 12 s.
        let b = stage_budget("stage3", 160.0);
        assert!((b - 0.8).abs() < 1e-9, "{b}");
        // The shares of what is still to run sum to one: stage 2 then takes 0.2 / 0.36 of what is left.
        let b = stage_budget("stage2", 360.0);
        assert!((b - (200.0 - 25.0) / 60.0).abs() < 1e-9, "{b}");
        // No time left: the smallest budget, never a negative one.
        assert_eq!(stage_budget("stage3", 0.0), MIN_BUDGET_MIN);
        assert_eq!(stage_budget("stage2", -30.0), MIN_BUDGET_MIN);
    }

    #[test]
    fn a_killed_attempt_lasts_until_the_last_write_of_its_run() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::write(dir.path().join("metrics.jsonl"), "{}\n").expect("written");
        let written = now_s();
        let t = killed_attempt_s(dir.path(), written - 5.0);
        assert!((4.0..=7.0).contains(&t), "{t}");
        // An attempt that wrote nothing after it started lasted nothing.
        assert_eq!(killed_attempt_s(dir.path(), written + 60.0), 0.0);
    }

    #[test]
    fn each_stage_runs_from_the_previous_one_with_its_budget_flag() {
        let l = Layout::new(Path::new("/d"));
        let mut args = DemoArgs {
            out: "/d".into(),
            logs: 16,
            seed: 3,
            pictures: 1,
            minutes: 15.0,
            preset: "small".into(),
            steps: None,
            force: false,
        };
        let line = |name: &str, args: &DemoArgs| stage_command(name, &l, args, 0.5).join(" ");
        assert_eq!(
            line("stage2", &args),
            "train rft --init /d/stage1 --dataset /d/dataset --out /d/stage2 --minutes 0.50 --seed 3"
        );
        assert!(line("stage3", &args)
            .ends_with("--actor /d/stage2 --dataset /d/dataset --out /d/stage3 --data-minutes 0.50 --seed 3"));
        args.steps = Some(4);
        assert!(line("stage1", &args).ends_with("--preset small --steps 4 --seed 3"));
        assert!(line("stage3", &args).ends_with("--steps 4 --stride 4 --seed 3"));
    }
}
