//! `bench plan`: one-observation latency of the planner with its critic, as the paper's Fig. S1 breaks it down —
//! the first candidate (both encoders, the prefill and the greedy action tail), a further candidate (its tail
//! only, from the shared prefix), scoring the K = 4 candidates, one refinement, and the whole K = 4 plan. At a
//! preset the weights are seeded random (latency does not depend on them); [`run_with`] times a trained actor
//! and critic (`bench plan --checkpoint`).

use burn::tensor::{Tensor, TensorData};

use super::{Critic, CriticConfig, POSE_DIMS};
use crate::actor::bench::{preset_actor, synthetic_observation, time, BenchRecord};
use crate::actor::{ActionDecoding, Actor, ActorRequest};
use crate::error::{ModelError, Result};
use crate::tokenizer::TextTokenizer;

/// Candidates of the whole-plan measurement (the paper's K = 4).
pub const BENCH_K: usize = 4;

/// Runs the bench at `preset_name` for `runs` timed runs after one warm-up, on the CPU device.
pub fn run(preset_name: &str, runs: usize) -> Result<Vec<BenchRecord>> {
    let (actor, tok) = preset_actor(preset_name)?;
    let critic = Critic::new(CriticConfig::for_actor(actor.config.vlm.text.hidden_size), 0, &actor.device())?;
    run_with(&actor, &critic, &tok, runs)
}

/// Runs the bench for a given actor and critic (a seeded noise observation of the actor's camera sizes) for
/// `runs` timed runs after one warm-up.
pub fn run_with(actor: &Actor, critic: &Critic, tok: &TextTokenizer, runs: usize) -> Result<Vec<BenchRecord>> {
    if critic.config.d_model != actor.config.vlm.text.hidden_size {
        return Err(ModelError::Input(format!(
            "bench plan: the critic reads {}-wide hidden states, the actor writes {}",
            critic.config.d_model, actor.config.vlm.text.hidden_size
        )));
    }
    let device = actor.device();
    let obs = synthetic_observation(&actor.config, 7, false);
    let poses = critic.config.poses;
    // Straight candidates at 2, 4, 6 and 8 m/s (the heads' cost does not depend on the values).
    let trajectories: Vec<f32> =
        (0..BENCH_K).flat_map(|k| (1..=poses).flat_map(move |i| [(k as f32 + 1.0) * i as f32, 0.0, 0.0])).collect();
    let trajs = Tensor::<4>::from_data(TensorData::new(trajectories, [1, BENCH_K, poses, POSE_DIMS]), &device);
    let tau0 = trajs.clone().narrow(1, 0, 1).reshape([1, poses, POSE_DIMS]);
    let names = ["plan_first_candidate", "plan_further_candidate", "plan_score", "plan_refine", "plan_total_k4"];
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let env_of = |prefix: &crate::actor::ActorPrefix| {
        prefix.env.clone().ok_or_else(|| ModelError::Input("bench plan: the prompt has no environment tokens".into()))
    };
    for run in 0..=runs {
        let sampling = ActionDecoding::Sample { temperature: 1.0, seed: run as u64 };
        let ((prefix, _), first) = time(|| {
            let prepared = actor.prepare(tok, &obs, &ActorRequest::default())?;
            let prefix = actor.prefill_prepared(&prepared);
            let greedy = actor.decode_actions(&prefix, ActionDecoding::Greedy)?;
            Ok((prefix, greedy))
        })?;
        let (_, further) = time(|| actor.decode_candidates(&prefix, 0, 1, sampling))?;
        let env = env_of(&prefix)?;
        let (_, score) = time(|| {
            let env_h = critic.project(env.clone());
            Ok(critic.score(trajs.clone(), critic.pool(env_h)).into_data())
        })?;
        let env_h = critic.project(env);
        let (_, refine) = time(|| Ok(critic.refine(tau0.clone(), env_h.clone()).into_data()))?;
        let (_, total) = time(|| {
            let prepared = actor.prepare(tok, &obs, &ActorRequest::default())?;
            let prefix = actor.prefill_prepared(&prepared);
            let _greedy = actor.decode_actions(&prefix, ActionDecoding::Greedy)?;
            let _further = actor.decode_candidates(&prefix, 0, BENCH_K - 1, sampling)?;
            let env_h = critic.project(env_of(&prefix)?);
            let _scores = critic.score(trajs.clone(), critic.pool(env_h.clone())).into_data();
            Ok(critic.refine(tau0.clone(), env_h).into_data())
        })?;
        if run > 0 {
            for (s, v) in samples.iter_mut().zip([first, further, score, refine, total]) {
                s.push(v);
            }
        }
    }
    Ok(names.iter().zip(samples).map(|(n, s)| BenchRecord { name: (*n).to_string(), samples_ms: s }).collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_measurement_has_one_sample_per_run() {
        let records = super::run("tiny", 2).expect("runs");
        let names: Vec<&str> = records.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            ["plan_first_candidate", "plan_further_candidate", "plan_score", "plan_refine", "plan_total_k4"]
        );
        assert!(records.iter().all(|r| r.samples_ms.len() == 2 && r.samples_ms.iter().all(|v| *v >= 0.0)));
    }
}
