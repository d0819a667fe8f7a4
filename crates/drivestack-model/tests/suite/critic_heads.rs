//! The critic's heads on the tiny actor's real environment tokens: they train through Adam, the score head learns
//! to order one scene's candidates and the refinement head moves the second-best candidate towards the best
//! without leaving its bounds; the actor is not touched.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{Actor, ActorRequest};
use drivestack_model::burn::optim::{AdamConfig, GradientsParams};
use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_model::cpu_device;
use drivestack_model::critic::loss::{refine_loss, score_loss, RANK_TEMPERATURE, RANK_WEIGHT};
use drivestack_model::critic::{environment_tokens, Critic, CriticConfig};

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

/// Three straight candidates of 8 poses at 0.5 s: `speeds` m/s along x, heading 0.
fn candidates(speeds: &[f32]) -> Vec<f32> {
    speeds.iter().flat_map(|&v| (1..=8).flat_map(move |i| [v * 0.5 * i as f32, 0.0, 0.0])).collect()
}

#[test]
fn the_heads_learn_to_rank_and_refine_on_the_actors_environment_tokens() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let device = cpu_device();
    let actor = Actor::new(p.config.clone(), p.special, 3, &device).expect("actor");
    let obs = synthetic_observation(&p.config, 1, false);
    let out = actor.forward(tok, &obs, &ActorRequest { hidden: true, ..Default::default() }).expect("forward");
    let env = environment_tokens(out.hidden.expect("hidden"), &out.env_positions).expect("env tokens");
    let d = p.config.vlm.text.hidden_size;
    assert_eq!(env.dims(), [1, out.env_positions.len(), d]);
    // The prefill that serves decoding returns the same tokens: the critic needs no second pass.
    let prefix = actor.prefill(tok, &obs).expect("prefill");
    let (a, b) = (host(prefix.env.expect("environment tokens")), host(env.clone()));
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5), "prefill and forward disagree");

    let ad = device.clone().autodiff();
    // The actor's tokens enter as data: the heads train, the actor does not.
    let env = Tensor::<3>::from_data(env.into_data(), &ad);
    let config = CriticConfig { d_h: 32, score_hidden: 64, ..CriticConfig::for_actor(d) };
    let trajs = Tensor::<4>::from_data(TensorData::new(candidates(&[2.0, 6.0, 10.0]), [1, 3, 8, 3]), &ad);
    // The middle speed is best, the fastest worst.
    let targets = vec![vec![0.6f32, 0.9, 0.1]];
    let train = |lambda: f64| {
        let mut critic = Critic::new(config.clone(), 5, &ad).expect("critic");
        let mut optim = AdamConfig::new().init();
        for _ in 0..150 {
            let s = critic.score(trajs.clone(), critic.pool(critic.project(env.clone())));
            let loss = score_loss(s, &targets, lambda, RANK_TEMPERATURE).expect("loss");
            let grads = GradientsParams::from_grads(loss.backward(), &critic);
            critic = optim.step(3e-3, critic, grads);
        }
        let s = host(critic.score(trajs.clone(), critic.pool(critic.project(env.clone()))));
        (critic, s)
    };
    // The regression alone calibrates: the scores approach their targets, in their order.
    let (_, s) = train(0.0);
    assert!(s[1] > s[0] && s[0] > s[2], "scores {s:?} do not follow the targets 0.6 / 0.9 / 0.1");
    assert!(s.iter().zip(&targets[0]).all(|(a, b)| (a - b).abs() < 0.1), "scores {s:?}");
    // The rank term pulls the scene's best and worst apart beyond their targets' gap.
    let (mut critic, r) = train(RANK_WEIGHT);
    assert!(r[1] - r[2] > s[1] - s[2] && r[1] - r[2] > 0.8, "rank-trained {r:?}, regression-trained {s:?}");

    // Refinement from the second-best (2 m/s) to the best (6 m/s, up to 16 m away at 4 s): the correction moves
    // every pose towards the target and stops at Δ_max = 3 m.
    let tau0 = trajs.clone().narrow(1, 0, 1).reshape([1, 8, 3]);
    let best = trajs.narrow(1, 1, 1).reshape([1, 8, 3]);
    let before = host(refine_loss(critic.refine(tau0.clone(), critic.project(env.clone())), best.clone()))[0];
    let mut optim = AdamConfig::new().init();
    for _ in 0..150 {
        let refined = critic.refine(tau0.clone(), critic.project(env.clone()));
        let grads = GradientsParams::from_grads(refine_loss(refined, best.clone()).backward(), &critic);
        critic = optim.step(3e-3, critic, grads);
    }
    let refined = critic.refine(tau0.clone(), critic.project(env.clone()));
    let after = host(refine_loss(refined.clone(), best.clone()))[0];
    assert!(after < 0.8 * before, "refinement loss {before} -> {after}");
    let (r, t0, b) = (host(refined), host(tau0), host(best));
    for i in (0..24).step_by(3) {
        let dx = r[i] - t0[i];
        assert!(dx > 0.0 && dx <= 3.0 + 1e-4, "pose {}: moved {dx} m towards {} m", i / 3, b[i] - t0[i]);
    }
}
