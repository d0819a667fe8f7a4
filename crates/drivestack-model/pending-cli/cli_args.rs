// Clap arguments of `drivestack inspect hf` and `drivestack bench model`, to move back into
// crates/drivestack/src/cli.rs when the model crate joins the workspace build.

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
