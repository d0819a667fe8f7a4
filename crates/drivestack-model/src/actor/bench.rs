//! `bench actor`: one-sample latency of the actor broken down as the paper's Fig. S1 — BEV encoder, vision
//! encoder, decoder prefill, one action-token step, the first (greedy) candidate and a further (sampled)
//! candidate decoded from the shared prefix. Weights are seeded random (latency does not depend on them).

use std::time::Instant;

use drivestack_scene::{navsim_rig, Camera, DrivingCommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::ActorConfig;
use super::model::{ActionDecoding, Actor, ActorRequest, ChwImage, Observation};
use super::presets::preset;
use super::prompt::{EgoState, HISTORY_FRAMES};
use crate::error::{ModelError, Result};

/// One bench result: every timed run, so that callers can report the median, minimum and maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRecord {
    /// Bench name (`actor_*`).
    pub name: String,
    /// Latency of each timed run (the warm-up excluded), milliseconds, in run order.
    pub samples_ms: Vec<f64>,
}

fn noise_image(w: usize, h: usize, rng: &mut ChaCha8Rng) -> ChwImage {
    ChwImage { width: w, height: h, data: (0..3 * w * h).map(|_| rng.random::<u8>()).collect() }
}

/// A seeded observation for `config`: noise images, the NAVSIM rig's calibrations of the BEV cameras fitted to
/// the BEV image size, a straight command and a steady 8 m/s ego.
pub fn synthetic_observation(config: &ActorConfig, seed: u64, paired: bool) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (fw, fh) = (config.front_size.0 as usize, config.front_size.1 as usize);
    let (bw, bh) = config.bev.image_size;
    let rig = navsim_rig();
    let calib: Vec<Camera> =
        config.bev_cameras.iter().filter_map(|n| rig.iter().find(|c| c.name == *n)).map(|c| c.fitted(bw, bh)).collect();
    let history = std::array::from_fn(|j| [-((HISTORY_FRAMES - 1 - j) as f64) * 4.0, 0.0, 0.0]);
    Observation {
        command: DrivingCommand::Straight,
        ego: EgoState { speed: 8.0, acceleration: [0.0, 0.0], history },
        front: noise_image(fw, fh, &mut rng),
        raster_front: paired.then(|| noise_image(fw, fh, &mut rng)),
        bev_images: calib.iter().map(|_| noise_image(bw as usize, bh as usize, &mut rng)).collect(),
        bev_calibrations: calib,
        previous_bev: None,
    }
}

/// `f`'s result and its wall time in milliseconds.
pub(crate) fn time<T>(f: impl FnOnce() -> Result<T>) -> Result<(T, f64)> {
    let t = Instant::now();
    let out = f()?;
    Ok((out, t.elapsed().as_secs_f64() * 1e3))
}

/// The seeded random actor of preset `preset_name` on the CPU device, with the preset's tokenizer: what the
/// latency benches time (latency does not depend on the weights).
pub fn preset_actor(preset_name: &str) -> Result<(Actor, crate::tokenizer::TextTokenizer)> {
    let p = preset(preset_name)?;
    let tok =
        p.tokenizer.ok_or_else(|| ModelError::Input(format!("preset `{preset_name}` has no built-in tokenizer")))?;
    let actor = Actor::new(p.config, p.special, 0, &crate::cpu_device())?;
    Ok((actor, tok))
}

/// Runs the bench at `preset_name` (`small` for the CPU numbers; `paper` needs 4B weights) for `runs` timed runs
/// after one warm-up, on the CPU device.
pub fn run(preset_name: &str, runs: usize) -> Result<Vec<BenchRecord>> {
    let (actor, tok) = preset_actor(preset_name)?;
    let obs = synthetic_observation(&actor.config, 7, false);
    let names = [
        "actor_bev_encoder",
        "actor_vision_encoder",
        "actor_prefill",
        "actor_action_token",
        "actor_first_candidate",
        "actor_further_candidate",
    ];
    // The decoder inputs do not change between runs (same observation, same weights): encode them once, so the
    // loop does not run both encoders a second, untimed time per run.
    let prepared = actor.prepare(&tok, &obs, &ActorRequest::default())?;
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for run in 0..=runs {
        let (_, bev) = time(|| Ok(actor.encode_bev(&obs)?.map(|t| t.sum().into_data())))?;
        let (_, vis) = time(|| Ok(actor.encode_front(&obs)?.embeds.sum().into_data()))?;
        let (prefix, pre) = time(|| {
            let p = actor.prefill_prepared(&prepared);
            let _ = p.logits.clone().sum().into_data();
            Ok(p)
        })?;
        let token =
            prefix.logits.clone().argmax(1).into_data().convert::<i64>().try_to_vec::<i64>().map_err(|e| {
                ModelError::Input(format!("bench actor: the prefill's argmax does not read back: {e:?}"))
            })?;
        let first_id =
            *token.first().ok_or_else(|| ModelError::Input("bench actor: the prefill returned no logits row".into()))?
                as u32;
        let mut cache = prefix.cache.clone();
        let (_, step) = time(|| Ok(actor.vlm.decode(&[first_id], &mut cache)?.sum().into_data()))?;
        let (_, first) = time(|| actor.decode_actions(&prefix, ActionDecoding::Greedy))?;
        let sampling = ActionDecoding::Sample { temperature: 1.0, seed: run as u64 };
        let (_, further) = time(|| actor.decode_actions(&prefix, sampling))?;
        if run > 0 {
            for (s, v) in samples.iter_mut().zip([bev, vis, pre, step, first, further]) {
                s.push(v);
            }
        }
    }
    Ok(names.iter().zip(samples).map(|(n, s)| BenchRecord { name: (*n).to_string(), samples_ms: s }).collect())
}
