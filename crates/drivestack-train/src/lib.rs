//! DriveStack's training room (ARCHITECTURE §5): the policy's doors (a dataset scene to the actor's
//! observation, action tokens to a trajectory), stage 1 — supervised fine-tuning with Render-Teacher Alignment
//! (paper §3.3) — with its losses, schedule, resumable run directories, and the evaluation of a run's
//! checkpoint on the benchmark; the pieces of stage 2 (GRPO's reward, advantages and objective, §3.4).
//!
//! Stage 1 starts from scratch (`tiny`, `small`) or from a Hugging Face Qwen3-VL checkpoint (`init.vlm`, which
//! the `paper` preset requires; only a tiny checkpoint has been trained here, on the CPU). Partial: the stage-2
//! trainer and stage 3 are not here yet.

pub mod bench;
pub mod config;
pub mod error;
pub mod eval;
pub mod grpo;
pub mod losses;
pub mod observe;
pub mod run;
pub mod sample;
pub mod schedule;
pub mod sft;

pub use config::{BevSwitch, Budget, InitConfig, MseMode, SftConfig, Trainable};
pub use error::{Result, TrainError};
pub use sft::{train_sft, SftData, SftHooks, SftOutcome, StepMetrics};
