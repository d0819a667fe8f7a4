//! DriveStack's training room (ARCHITECTURE §5): the policy's doors (a dataset scene to the actor's
//! observation, action tokens to a trajectory), stage 1 — supervised fine-tuning with Render-Teacher Alignment
//! (paper §3.3) — with its losses, schedule, resumable run directories, and the evaluation of a run's
//! checkpoint on the benchmark.
//!
//! Partial: stages 2 and 3, the `paper` preset (Qwen3-VL weights), padded batches of different prompt layouts
//! (samples are grouped by layout instead) and decoding through the generic generation stack are not here yet.

pub mod bench;
pub mod config;
pub mod error;
pub mod eval;
pub mod losses;
pub mod observe;
pub mod run;
pub mod sample;
pub mod schedule;
pub mod sft;

pub use config::{BevSwitch, Budget, InitConfig, MseMode, SftConfig, Trainable};
pub use error::{Result, TrainError};
pub use sft::{train_sft, SftData, SftHooks, SftOutcome, StepMetrics};
