//! `drivestack bench train`: the speed of one stage-1 optimiser step (forward, backward and AdamW over the
//! default batch of a preset, with every `L_SFT` term on) on a small synthetic world.

use std::time::Instant;

use drivestack_scene::Map;
use drivestack_world::{generate_world, WorldConfig};

use crate::config::{Budget, SftConfig};
use crate::error::{Result, TrainError};
use crate::sample::SceneSource;
use crate::sft::{SftData, Trainer};

/// The timed runs of one bench.
#[derive(Debug, Clone)]
pub struct TrainBench {
    /// The preset.
    pub preset: String,
    /// Samples per step (the preset's default batch).
    pub batch: usize,
    /// Data-parallel threads.
    pub workers: usize,
    /// Milliseconds of each timed step (after one warm-up step).
    pub step_ms: Vec<f64>,
}

/// Times `runs` optimiser steps of `preset`'s default stage-1 configuration after one warm-up step.
pub fn run(preset: &str, runs: usize) -> Result<TrainBench> {
    if runs == 0 {
        return Err(TrainError::Input("bench train needs at least 1 run".into()));
    }
    let world_cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
    let world = generate_world(&world_cfg, 3, 2, |_| ()).map_err(|e| TrainError::Input(e.to_string()))?;
    let maps = world.maps.iter().map(|m| (m.name.clone(), Map::new(m.clone()))).collect();
    let scenes: Vec<_> = world.logs.iter().flat_map(|l| l.scenes.iter().cloned()).collect();
    let mut cfg = SftConfig::for_preset(preset);
    cfg.budget = Budget::Steps(runs as u64 + 1);
    let data = SftData {
        train: SceneSource { scenes: &scenes, maps: &maps, world_seed: Some(3), images: None },
        val: None,
        identity: "bench world".into(),
        codebook: None,
    };
    let mut trainer = Trainer::in_memory(&cfg, &data)?;
    let mut step_ms = Vec::with_capacity(runs);
    for k in 0..=runs {
        let t0 = Instant::now();
        trainer.step(1e-4)?;
        if k > 0 {
            step_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(TrainBench { preset: preset.to_string(), batch: cfg.batch, workers: trainer.workers(), step_ms })
}
