//! `drivestack inspect hf` (the model on stored inputs, or an image and a prompt) and `drivestack bench model`.

use crate::bench::Measurement;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use drivestack_model::inspect::{bench, bench_model as load_bench_model, describe_image, inspect_hf};
use drivestack_model::{cpu_device, Qwen3Vl};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Subcommand)]
pub enum InspectCommand {
    /// A Hugging Face layout checkpoint: `--inputs IN --out OUT` writes `logits`, `position_ids`, `rope_deltas`,
    /// `text.layer.{i}.out` and the greedy `generate.sequences`; `--image FILE --prompt TEXT` prints the greedy
    /// continuation (needs `tokenizer.json`).
    Hf(InspectHfArgs),
}

#[derive(Debug, Args)]
pub struct InspectHfArgs {
    /// Checkpoint directory (`config.json` + safetensors).
    #[arg(long)]
    pub model: PathBuf,
    /// Safetensors file with `input_ids`, `pixel_values`, `image_grid_thw` (+ `attention_mask`,
    /// `mm_token_type_ids`).
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// Output safetensors file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Image file (PNG / JPEG).
    #[arg(long)]
    pub image: Option<PathBuf>,
    /// User prompt text.
    #[arg(long)]
    pub prompt: Option<String>,
    /// Greedy tokens to generate.
    #[arg(long, default_value_t = 8)]
    pub max_new_tokens: usize,
}

#[derive(Debug, Args)]
pub struct BenchModelArgs {
    /// Checkpoint directory in the Hugging Face layout; default: the `small` preset with seeded random weights.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Measured runs (after one warm-up run).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Decode steps per run.
    #[arg(long, default_value_t = 16)]
    pub decode_tokens: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchActorArgs {
    /// Actor preset (`tiny`, `small`; `paper` needs the 4B weights' memory).
    #[arg(long, default_value = "small")]
    pub preset: String,
    /// Measured runs (after one warm-up run).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchPlanArgs {
    /// Actor preset timed with seeded random weights when no --checkpoint is given.
    #[arg(long, default_value = "small", conflicts_with = "checkpoint")]
    pub preset: String,
    /// A critic run (`train critic`) or one of its checkpoints: times its critic and the actor it serves.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Measured runs (after one warm-up run).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// One JSON object per measurement.
    #[arg(long)]
    pub json: bool,
}

/// `drivestack inspect …`.
pub fn run(c: &InspectCommand) -> Result<ExitCode> {
    match c {
        InspectCommand::Hf(a) => hf(a),
    }
}

/// `inspect hf`: with `--inputs`/`--out`, writes the reference-named outputs; with `--image`/`--prompt`, prints
/// the greedy continuation.
pub fn hf(args: &InspectHfArgs) -> Result<ExitCode> {
    let device = cpu_device();
    let model = Qwen3Vl::load_dir(&args.model, &device)
        .with_context(|| format!("loading the checkpoint in {}", args.model.display()))?;
    match (&args.inputs, &args.out, &args.image, &args.prompt) {
        (Some(inputs), Some(out), None, None) => {
            let tokens = inspect_hf(&model, inputs, out, args.max_new_tokens)?;
            println!("wrote {} (greedy tokens {tokens:?})", out.display());
        }
        (None, None, Some(image), Some(prompt)) => {
            let text = describe_image(&model, &args.model, image, prompt, args.max_new_tokens)?;
            println!("{text}");
        }
        _ => bail!("give either --inputs and --out, or --image and --prompt"),
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench model`: prefill latency and decode throughput of the `small` preset at 1 and 2 threads.
pub fn bench_model(args: &BenchModelArgs) -> Result<ExitCode> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let device = cpu_device();
    let model = load_bench_model(args.model.as_deref(), &device)?;
    // The bench names stay those of the preset (they are tracked across runs); `model` says what was measured.
    let measured = args.model.as_ref().map_or_else(|| "small".to_string(), |d| d.display().to_string());
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        let t = pool.install(|| bench(&model, args.runs, args.decode_tokens))?;
        Measurement::from_values(&format!("prefill_small_t{threads}"), "ms", &t.prefill_ms_runs)
            .with("threads", threads)
            .with("model", measured.as_str())
            .with("prompt_tokens", t.prompt_tokens)
            .print(args.json);
        Measurement::from_values(&format!("decode_small_t{threads}"), "tokens/s", &t.decode_runs)
            .with("threads", threads)
            .with("model", measured.as_str())
            .with("decode_tokens", args.decode_tokens)
            .print(args.json);
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench actor`: one-sample latency of the DriveStack-VLA actor broken down as the paper's Fig. S1 (BEV encoder,
/// vision encoder, prefill, one action token, first candidate, further candidate from the shared prefix).
pub fn bench_actor(args: &BenchActorArgs) -> Result<ExitCode> {
    print_latencies(args, "the actor", drivestack_model::actor::bench::run)
}

/// `bench plan`: the planner with its critic (first candidate, a further one, scoring, refinement, K = 4 plan),
/// at a preset with random weights or for a critic run's critic and actor.
pub fn bench_plan(args: &BenchPlanArgs) -> Result<ExitCode> {
    let Some(ck) = &args.checkpoint else {
        let actor_args = BenchActorArgs { preset: args.preset.clone(), runs: args.runs, json: args.json };
        return print_latencies(&actor_args, "the planner", drivestack_model::critic::bench::run);
    };
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if !drivestack_train::planner::is_critic_run(ck) {
        bail!("{}: not a critic run (`drivestack train critic` writes one) nor one of its checkpoints", ck.display());
    }
    let planner = drivestack_train::planner::CriticPlanner::load(ck, Default::default())
        .with_context(|| format!("loading the critic run {}", ck.display()))?;
    let records = drivestack_model::critic::bench::run_with(&planner.actor, &planner.critic, &planner.tok, args.runs)
        .with_context(|| format!("benchmarking the planner of {}", ck.display()))?;
    let checkpoint = planner.critic_checkpoint.display().to_string();
    for r in records {
        Measurement::from_values(&r.name, "ms", &r.samples_ms)
            .with("checkpoint", checkpoint.as_str())
            .with("threads", rayon::current_num_threads())
            .print(args.json);
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs a latency bench of the model room at `args.preset` and prints each measurement (median, min and max
/// of the timed runs the library returns).
fn print_latencies(
    args: &BenchActorArgs,
    what: &str,
    bench: fn(&str, usize) -> drivestack_model::Result<Vec<drivestack_model::actor::bench::BenchRecord>>,
) -> Result<ExitCode> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let records = bench(&args.preset, args.runs)
        .with_context(|| format!("benchmarking {what} at the `{}` preset", args.preset))?;
    for r in records {
        Measurement::from_values(&r.name, "ms", &r.samples_ms)
            .with("preset", args.preset.as_str())
            .with("threads", rayon::current_num_threads())
            .print(args.json);
    }
    Ok(ExitCode::SUCCESS)
}
