//! DriveStack's training room (ARCHITECTURE §5): the policy's doors (a dataset scene to the actor's
//! observation, action tokens to a trajectory), stage 1 — supervised fine-tuning with Render-Teacher Alignment
//! (paper §3.3) — with its losses, schedule, resumable run directories, and the evaluation of a run's
//! checkpoint on the benchmark; stage 2 — GRPO with the scorer as reward against a frozen stage-1 reference
//! (§3.4) — with its reward, advantages, objective and resumable trainer.
//!
//! Stage 1 starts from scratch (`tiny`, `small`) or from a Hugging Face Qwen3-VL checkpoint (`init.vlm`, which
//! the `paper` preset requires; only a tiny checkpoint has been trained here, on the CPU). Stage 2 starts from a
//! stage-1 checkpoint. Stage 3 — the self-critic (§3.5) — makes its candidate data from the actor's checkpoints
//! and trains the score and refinement heads; its planner ranks, gates and refines K candidates of one prefill,
//! and the Fig. S1 sweep measures it over K.

pub mod attention;
pub mod bench;
pub mod bev_target;
pub mod config;
pub mod critic_data;
pub mod critic_train;
pub mod error;
pub mod eval;
pub mod grpo;
pub mod losses;
pub mod observe;
pub mod planner;
pub mod rft;
pub mod run;
pub mod sample;
pub mod schedule;
pub mod sft;
pub mod sweep;

pub use config::{
    BevSwitch, Budget, InitConfig, MaskGrad, MseMode, RftConfig, RftTrainable, SftConfig, TokenNorm, Trainable,
};
pub use critic_train::{train_critic, CriticHooks, CriticMetrics, CriticOutcome, CriticTrainConfig};
pub use error::{Result, TrainError};
pub use rft::{train_rft, RftData, RftHooks, RftMetrics, RftOutcome};
pub use sft::{train_sft, SftData, SftHooks, SftOutcome, StepMetrics};

#[cfg(test)]
pub(crate) mod test_support {
    use std::collections::BTreeMap;

    use drivestack_scene::{Map, Scene};
    use drivestack_world::{generate_world, WorldConfig};

    /// 6 scenes of a 2-log world of 9 s (fast in debug builds; 3 steps of 2 samples per epoch, so that a resumed
    /// run crosses an epoch and reshuffles with the restored RNG) and its maps.
    pub fn world() -> (Vec<Scene>, BTreeMap<String, Map>) {
        let cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
        let w = generate_world(&cfg, 5, 2, |_| ()).expect("the small world simulates");
        let maps = w.maps.iter().map(|m| (m.name.clone(), Map::new(m.clone()))).collect();
        let scenes = w.logs.iter().flat_map(|l| l.scenes.iter().cloned()).take(6).collect();
        (scenes, maps)
    }

    /// A tiny stage-1 run of `steps` steps on `scenes` in `dir` with a checkpoint after every step (the newest 3
    /// kept): the actor run stage 3 samples candidates from.
    pub fn stage1_run(dir: &std::path::Path, scenes: &[Scene], maps: &BTreeMap<String, Map>, steps: u64) {
        use crate::sample::SceneSource;
        let mut c = crate::SftConfig::for_preset("tiny");
        c.batch = 2;
        c.workers = 1;
        c.budget = crate::Budget::Steps(steps);
        c.codebook.scales = 4;
        c.codebook.codes = 8;
        c.data.val_split = None;
        c.checkpoint.every_steps = 1;
        c.checkpoint.keep_last = 3;
        let data = crate::SftData {
            train: SceneSource { scenes, maps, world_seed: Some(5), images: None },
            val: None,
            identity: "test world".into(),
            codebook: None,
        };
        crate::train_sft(dir, &c, &data, &crate::SftHooks::default()).expect("stage 1 trains");
    }
}
