//! Training works end to end: the `tiny` actor, on an autodiff device with Adam, memorises one scene's expert
//! action tokens (cross-entropy near 0, greedy decoding returns the target) in under 200 steps.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{action_cross_entropy, ActionDecoding, Actor, ActorRequest};
use drivestack_model::burn::module::Module;
use drivestack_model::burn::optim::{AdamConfig, GradientsParams};
use drivestack_model::cpu_device;
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

#[test]
fn tiny_actor_overfits_one_scene_in_under_200_steps() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let device = cpu_device().autodiff();
    let mut actor = Actor::new(p.config.clone(), p.special, 11, &device).expect("actor");
    let obs = synthetic_observation(&p.config, 9, false);
    let v = p.config.vocab;
    let target: Vec<u32> = (0..TOKENS_PER_TRAJECTORY as u32)
        .map(|j| if j % 2 == 0 { v.scale_id((5 * j + 1) % v.scales) } else { v.code_id((7 * j + 2) % v.codes) })
        .collect();
    let mut full = target.clone();
    full.push(v.end_id);
    let req = ActorRequest { targets: Some(target.clone()), action_logits: true, ..Default::default() };
    let mut optim = AdamConfig::new().init();
    let mut last = f32::INFINITY;
    let mut first = None;
    let mut steps = 0;
    for step in 0..200 {
        let out = actor.forward(tok, &obs, &req).expect("forward");
        let loss = action_cross_entropy(out.action_logits.expect("logits"), std::slice::from_ref(&full));
        last = loss.clone().into_scalar();
        first.get_or_insert(last);
        steps = step + 1;
        if last < 0.01 {
            break;
        }
        let grads = GradientsParams::from_grads(loss.backward(), &actor);
        actor = optim.step(3e-3, actor, grads);
    }
    let first = first.expect("one step");
    eprintln!("overfit: cross-entropy {first:.4} -> {last:.5} in {steps} steps");
    assert!(first > 1.0, "an untrained actor is uncertain (CE {first})");
    assert!(last < 0.01, "cross-entropy after {steps} steps: {last} (from {first})");
    assert!(steps < 200);
    let inference = actor.valid();
    let prefix = inference.prefill(tok, &obs).expect("prefill");
    let decoded = inference.decode_actions(&prefix, ActionDecoding::Greedy).expect("decode");
    assert_eq!(decoded.tokens, vec![target]);
    // The overfit tail is near-certain: mean CE < 0.01 over the 2S + 1 targets bounds each token's log-probability.
    assert!(decoded.logprobs[0].iter().all(|&lp| lp > -0.09), "{:?}", decoded.logprobs);
}
