//! Command-line arguments.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// DriveStack: a driving VLA research stack (synthetic NAVSIM-like world, scorer, renderer, model).
#[derive(Debug, Parser)]
#[command(name = "drivestack", version, propagate_version = true)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole DriveStack-VLA pipeline on the embedded default, within one deadline (15 minutes): generate a
    /// synthetic world (checked, its statistics and benchmark card), train stage 1 (SFT with Render-Teacher
    /// Alignment), stage 2 (GRPO) and stage 3 (the self-critic), evaluate every stage and the baselines on the
    /// test split, and write report.html / report.md with the table, training curves, candidate pictures and
    /// attention maps. Resumable: a second run on the same --out continues.
    Demo(DemoArgs),
    /// Generate a synthetic NAVSIM-like dataset (maps, logs, scenes) into a directory.
    Generate(GenerateArgs),
    /// Check a dataset or print its statistics.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Draw pictures of scenes.
    #[command(subcommand)]
    Render(RenderCommand),
    /// Measure speed (warm-up, then the median of several runs).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Score trajectories with NAVSIM's PDMS / EPDMS: one metric cache, or a planner on a dataset split.
    Score(ScoreArgs),
    /// The benchmark card of a dataset split: scenes per situation and driving command, the stationary share,
    /// and the baselines' scores (expert, constant velocity, PDM-Closed, ego-knn); writes benchmark.md and
    /// benchmark.json.
    Benchmark(BenchmarkArgs),
    /// Fit and evaluate the action codebook (trajectory ↔ scale and code tokens).
    #[command(subcommand)]
    Tokenizer(crate::commands::tokenizer::TokenizerCommand),
    /// Real NAVSIM data: import OpenScene logs, nuPlan maps and sensor blobs; build metric caches.
    #[command(subcommand)]
    Navsim(crate::commands::navsim::NavsimCommand),
    /// Train the policy: `train sft` is stage 1 (SFT with Render-Teacher Alignment), `train rft` stage 2 (GRPO
    /// from a stage-1 run), `train critic` stage 3 (the self-critic's heads); all resumable.
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Train(crate::commands::train::TrainCommand),
    /// Evaluate a run's checkpoint on a dataset split next to the benchmark's baselines (EPDMS, PDMS and every
    /// sub-score); writes eval.csv, eval.txt and plans.csv (each scene's plan: action tokens and poses).
    #[cfg(feature = "model")]
    Eval(crate::commands::train::EvalArgs),
    /// Plan one scene with a critic run (`train critic`): its candidates with predicted and true scores, the
    /// gate's choice and the refined plan, as text or JSON and as a BEV picture.
    #[cfg(feature = "model")]
    Plan(crate::commands::plan::PlanArgs),
    /// Run the Qwen3-VL backbone on stored inputs or an image and a prompt (what Hugging Face computes).
    #[cfg(feature = "model")]
    #[command(subcommand)]
    Inspect(crate::commands::inspect::InspectCommand),
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory: the dataset, each stage's run, evaluations, pictures and report.html / report.md. A
    /// directory holding a demo is resumed (finished stages are skipped, a cut stage continues).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Number of logs of the demo world (16 logs: 75 test scenes on seed 1).
    #[arg(long, default_value_t = 16)]
    pub logs: usize,
    /// Seed of the demo world (and of the training stages).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of scenes to draw.
    #[arg(long, default_value_t = 4)]
    pub pictures: usize,
    /// The overall deadline in minutes (world, three stages, evaluations and report), shared among the stages.
    #[arg(long, default_value_t = 15.0)]
    pub minutes: f64,
    /// Actor preset (`small`; `tiny` for a quick look).
    #[arg(long, default_value = "small")]
    pub preset: String,
    /// Fixed optimiser steps per training stage instead of the deadline's shares (stage 3 then plans its
    /// candidates on every 4th training scene): exact reruns and quick checks.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Start over: remove the output directory first.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Output dataset directory: created, or updated in place when it already holds a dataset (see --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of logs (each a continuous simulation; log i drives on map i % maps of the config).
    #[arg(long, default_value_t = 20)]
    pub logs: usize,
    /// Seed; the same seed and config give byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// World configuration (TOML); defaults are documented in configs/world.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Replace everything in an existing output directory. Without it, an existing dataset is updated in place:
    /// maps and scenes are rewritten, valid images are kept and missing or corrupt ones are rendered again.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Images to write: photo-style sensor images, teacher renders, both, or none.
    #[arg(long, value_enum, default_value_t = crate::commands::generate::ImageSet::All)]
    pub images: crate::commands::generate::ImageSet,
    /// Size of the photo-style images, WIDTHxHEIGHT.
    #[arg(long, default_value = "480x270", value_parser = crate::commands::generate::parse_size)]
    pub photo_size: (u32, u32),
    /// File format of the photo-style images (teacher renders are always PNG).
    #[arg(long, value_enum, default_value_t = crate::commands::generate::PhotoFormat::Jpg)]
    pub photo_format: crate::commands::generate::PhotoFormat,
    /// Size of the teacher renders, WIDTHxHEIGHT (RAP's 1920 x 1120 aspect by default).
    #[arg(long, default_value = "512x300", value_parser = crate::commands::generate::parse_size)]
    pub teacher_size: (u32, u32),
    /// Cameras of the photo-style images, comma-separated (default: all 8).
    #[arg(long, value_delimiter = ',', value_parser = crate::commands::generate::parse_camera)]
    pub cameras: Vec<drivestack_scene::CameraName>,
    /// Cameras of the teacher renders, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "CAM_F0",
        value_parser = crate::commands::generate::parse_camera
    )]
    pub teacher_cameras: Vec<drivestack_scene::CameraName>,
}

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Verify a dataset: manifest, every scene file (fields, tokens, timestamps, numbers), maps and images.
    /// Reports every problem with file and field; exits non-zero if there is any.
    Check {
        /// Dataset directory.
        dir: PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print statistics: logs and scenes per split, driving commands, situations, speeds, agents.
    Stats {
        /// Dataset directory.
        dir: PathBuf,
        /// Print the statistics as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum RenderCommand {
    /// A bird's-eye view of one scene: map layers, agents with headings, lights, ego history and expert future,
    /// with a legend.
    Bev(RenderBevArgs),
    /// A camera image of one scene: RAP's teacher render, a photo-style image, or the BEV semantic raster.
    Camera(RenderCameraArgs),
}

/// What `render camera` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraRenderStyle {
    /// RAP's rasterized twin (black background, flat colours, depth fade).
    Teacher,
    /// A photo-like image (textures, shading, seeded time of day and weather).
    Photo,
    /// The BEV semantic raster (±32 m, 0.25 m/px), channels as colours.
    BevRaster,
}

#[derive(Debug, Args)]
pub struct RenderCameraArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Scene token.
    #[arg(long)]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = CameraRenderStyle::Teacher)]
    pub style: CameraRenderStyle,
    /// Camera name (CAM_F0, CAM_L0, …, CAM_B0).
    #[arg(long, default_value = "CAM_F0")]
    pub camera: String,
    /// Image width in pixels (default 1920).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height in pixels (default 1120).
    #[arg(long)]
    pub height: Option<u32>,
    /// Seed of the photo style's look.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG file.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct RenderBevArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Scene token (see `dataset stats` or the files under scenes/).
    #[arg(long)]
    pub scene: String,
    /// Output PNG file.
    #[arg(long)]
    pub out: PathBuf,
    /// Half-width of the view in metres.
    #[arg(long, default_value_t = 40.0)]
    pub range: f64,
    /// Resolution in metres per pixel.
    #[arg(long, default_value_t = 0.1)]
    pub resolution: f64,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Generation speed: seconds to generate 1,000 scenes without images (bench `generate_1000_scenes`).
    Generate(BenchGenerateArgs),
    /// Teacher rendering speed: milliseconds per frame of 3 cameras at 1920 x 1120 on a dense synthetic scene
    /// (bench `render_teacher_3cam_1920x1120`).
    Render(BenchRenderArgs),
    /// Scorer speed: `score_batch_256` (proposals/s) and `score_single_human_filter` (ms).
    Score(BenchScoreArgs),
    /// Qwen3-VL speed on CPU at 1 and 2 threads: `prefill_small_t{1,2}` (ms) and `decode_small_t{1,2}`
    /// (tokens/s) for the `small` preset, or for the checkpoint of `--model` (named in the `model` field).
    #[cfg(feature = "model")]
    Model(crate::commands::inspect::BenchModelArgs),
    /// DriveStack-VLA actor latency per sample, broken down as the paper's Fig. S1: `actor_bev_encoder`,
    /// `actor_vision_encoder`, `actor_prefill`, `actor_action_token`, `actor_first_candidate`,
    /// `actor_further_candidate` (ms).
    #[cfg(feature = "model")]
    Actor(crate::commands::inspect::BenchActorArgs),
    /// Planner latency with the critic, as Fig. S1: `plan_first_candidate` (encoders, prefill, greedy tail),
    /// `plan_further_candidate` (one sampled tail from the shared prefix), `plan_score` (the K = 4 candidates),
    /// `plan_refine` (one refinement), `plan_total_k4` (ms): seeded random weights at `--preset`, or a critic
    /// run's heads and actor with `--checkpoint`.
    #[cfg(feature = "model")]
    Plan(crate::commands::inspect::BenchPlanArgs),
    /// Stage-1 training speed: `train_step_<preset>` (ms per optimiser step of the preset's default batch:
    /// forward, backward and AdamW with every L_SFT term) and `train_samples_per_s_<preset>`.
    #[cfg(feature = "model")]
    Train(crate::commands::train::BenchTrainArgs),
}

#[derive(Debug, Args)]
pub struct BenchGenerateArgs {
    /// Scenes to generate per run.
    #[arg(long, default_value_t = 1000)]
    pub scenes: usize,
    /// Measured runs (after one warm-up run).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

/// Score metric version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// navsim v1.1 PDMS.
    V1,
    /// navsim main EPDMS.
    V2,
}

/// Planner scored by `score --dataset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Planner {
    /// Straight ahead at the current speed (navsim's `ConstantVelocityAgent`).
    ConstantVelocity,
    /// PDM-Closed on the current frame (the metric cache's PDM-Closed reference).
    PdmClosed,
    /// The logged expert future (navsim's `HumanAgent`).
    Expert,
    /// The mean expert plan of the --knn training scenes nearest in ego state with the same driving command
    /// (fitted on the train split).
    EgoKnn,
}

#[derive(Debug, Args)]
pub struct ScoreArgs {
    /// A metric cache (the JSON interchange form); scores its `trajectory` or `--trajectories`.
    #[arg(long, conflicts_with = "dataset")]
    pub cache: Option<PathBuf>,
    /// The previous frame's cache (0.5 s earlier) for extended comfort.
    #[arg(long, requires = "cache")]
    pub prev: Option<PathBuf>,
    /// Metric version.
    #[arg(long, value_enum, default_value_t = Metric::V2)]
    pub metric: Metric,
    /// Turn the v2 human penalty filter off.
    #[arg(long)]
    pub no_human_filter: bool,
    /// A JSON list of trajectories (each 8 × [x, y, heading], ego-local), scored in one batch.
    #[arg(long, requires = "cache")]
    pub trajectories: Option<PathBuf>,
    /// One JSON object per trajectory (keys nc dac ddc tlc ep ttc lk hc ec c score; absent metrics null).
    #[arg(long)]
    pub json: bool,
    /// Add the 41 × 11 simulated states to the JSON output.
    #[arg(long, requires = "json")]
    pub states: bool,
    /// A dataset directory: build metric caches from its scenes and score `--planner` on `--split`.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Dataset split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Planner to score on the dataset.
    #[arg(long, value_enum, default_value_t = Planner::Expert)]
    pub planner: Planner,
    /// Neighbours of `--planner ego-knn` (training scenes averaged).
    #[arg(long, default_value_t = drivestack_pdm::baselines::EgoKnn::DEFAULT_K)]
    pub knn: usize,
    /// Per-token CSV (navsim's column names: EPDMS and its sub-scores, or PDMS v1's with `--metric v1`); default: a
    /// file in the temporary directory (its path is printed).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchmarkArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split to evaluate (ego-knn is always fitted on the train split).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Directory for benchmark.md and benchmark.json (default: the dataset directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the card as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Neighbours of the ego-knn baseline (training scenes averaged).
    #[arg(long, default_value_t = drivestack_pdm::baselines::EgoKnn::DEFAULT_K)]
    pub knn: usize,
}

#[derive(Debug, Args)]
pub struct BenchScoreArgs {
    /// Measured runs (after one warm-up run).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchRenderArgs {
    /// Measured runs (after three warm-up runs).
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}
