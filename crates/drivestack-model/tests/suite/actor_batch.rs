//! The batched pass: row `i` of a batch equals the single-sample pass of item `i` (logits, hidden states, the BEV
//! map, with and without teacher forcing, with a shared or a per-sample BEV encoding), gradients flow from every
//! row, and items of different prompt layouts are refused with a message that says so.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::bev::PreviousBev;
use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{action_cross_entropy, Actor, ActorRequest, BatchItem, EgoEncoding};
use drivestack_model::burn::tensor::Tensor;
use drivestack_model::cpu_device;
use drivestack_scene::{DrivingCommand, Pose2};
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn targets(scales: u32, codes: u32, shift: u32, vocab: drivestack_tokenizer::Vocabulary) -> Vec<u32> {
    (0..TOKENS_PER_TRAJECTORY as u32)
        .map(|j| if j % 2 == 0 { vocab.scale_id((j + shift) % scales) } else { vocab.code_id((3 * j + shift) % codes) })
        .collect()
}

#[test]
fn batch_rows_equal_single_passes() {
    for ego in [EgoEncoding::Embedding, EgoEncoding::Text] {
        let mut p = preset("tiny").expect("tiny");
        p.config.ego = ego;
        let tok = p.tokenizer.as_ref().expect("tokenizer");
        let actor = Actor::new(p.config.clone(), p.special, 5, &cpu_device()).expect("actor");
        let v = p.config.vocab;
        let a = synthetic_observation(&p.config, 1, false);
        let mut b = synthetic_observation(&p.config, 2, false);
        let mut c = synthetic_observation(&p.config, 3, false);
        // Different ego states give different text prompts; the embedded form keeps one layout.
        if ego == EgoEncoding::Embedding {
            b.ego.speed = 3.0;
            c.ego.acceleration = [-1.5, 0.2];
        }
        let obs = [&a, &b, &c];
        let tails: Vec<Vec<u32>> = (0..3).map(|k| targets(v.scales, v.codes, k, v)).collect();
        for teacher in [true, false] {
            let items: Vec<BatchItem> = obs
                .iter()
                .zip(&tails)
                .map(|(o, t)| BatchItem { obs: o, targets: teacher.then_some(t.as_slice()) })
                .collect();
            let req = ActorRequest { action_logits: true, hidden: true, ..Default::default() };
            let batch = actor.forward_batch(tok, &items, &req).expect("batch");
            let logits = batch.action_logits.expect("logits");
            let hidden = batch.hidden.expect("hidden");
            let bev = batch.bev.expect("bev");
            let rows = if teacher { TOKENS_PER_TRAJECTORY + 1 } else { 1 };
            assert_eq!(logits.dims()[..2], [3, rows]);
            assert_eq!(bev.dims()[0], 3);
            for (k, it) in items.iter().enumerate() {
                let single_req = ActorRequest {
                    targets: it.targets.map(<[u32]>::to_vec),
                    action_logits: true,
                    hidden: true,
                    ..Default::default()
                };
                let one = actor.forward(tok, it.obs, &single_req).expect("single");
                let d = max_abs_diff(&host(logits.clone().narrow(0, k, 1)), &host(one.action_logits.expect("logits")));
                assert!(d < 1e-4, "{ego:?}, teacher {teacher}: row {k}'s logits differ by {d}");
                let d = max_abs_diff(&host(hidden.clone().narrow(0, k, 1)), &host(one.hidden.expect("hidden")));
                assert!(d < 1e-4, "{ego:?}: row {k}'s hidden states differ by {d}");
                let d = max_abs_diff(&host(bev.clone().narrow(0, k, 1)), &host(one.bev.expect("bev")));
                assert!(d < 1e-5, "{ego:?}: row {k}'s BEV differs by {d}");
            }
            // The rows differ from each other (the batch is not one sample repeated).
            let d = max_abs_diff(&host(logits.clone().narrow(0, 0, 1)), &host(logits.clone().narrow(0, 1, 1)));
            assert!(d > 1e-3, "rows 0 and 1 are equal");
        }
        if ego == EgoEncoding::Text {
            // With ego text the three prompts differ in length only if the numbers do; they share speed 8 here,
            // so the layouts agree — change one speed to make them differ.
            let mut d = synthetic_observation(&p.config, 4, false);
            d.ego.speed = 12.25;
            d.ego.history[0] = [-13.5, 0.25, 0.125];
            let items = [BatchItem { obs: &a, targets: None }, BatchItem { obs: &d, targets: None }];
            let la = actor.layout(tok, &a, None).expect("layout").ids.len();
            let ld = actor.layout(tok, &d, None).expect("layout").ids.len();
            assert_ne!(la, ld, "the two ego texts tokenize to the same length");
            let err = actor.forward_batch(tok, &items, &ActorRequest::default()).err().expect("refused");
            assert!(err.to_string().contains("prompt layout"), "{err}");
        }
    }
}

#[test]
fn mixed_layouts_and_empty_batches_are_refused() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let actor = Actor::new(p.config.clone(), p.special, 5, &cpu_device()).expect("actor");
    let v = p.config.vocab;
    let a = synthetic_observation(&p.config, 1, false);
    let t = targets(v.scales, v.codes, 0, v);
    // Teacher-forced and prompt-only items do not share a layout.
    let items = [BatchItem { obs: &a, targets: Some(&t) }, BatchItem { obs: &a, targets: None }];
    let err = actor.forward_batch(tok, &items, &ActorRequest::default()).err().expect("refused");
    assert!(err.to_string().contains("batch item 1 has another prompt layout"), "{err}");
    // Another command text length.
    let mut b = synthetic_observation(&p.config, 2, false);
    b.command = DrivingCommand::Unknown;
    let la = actor.layout(tok, &a, None).expect("layout").ids.len();
    let lb = actor.layout(tok, &b, None).expect("layout").ids.len();
    assert_ne!(la, lb, "\"follow the route\" tokenizes to another length than \"go straight\"");
    let items = [BatchItem { obs: &a, targets: None }, BatchItem { obs: &b, targets: None }];
    assert!(actor.forward_batch(tok, &items, &ActorRequest::default()).is_err());
    let err = actor.forward_batch(tok, &[], &ActorRequest::default()).err().expect("refused");
    assert!(err.to_string().contains("empty batch"), "{err}");
}

#[test]
fn batch_with_paired_item_and_previous_bev_matches_single_passes() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let actor = Actor::new(p.config.clone(), p.special, 6, &cpu_device()).expect("actor");
    let a = synthetic_observation(&p.config, 1, true);
    let mut b = synthetic_observation(&p.config, 2, false);
    // A previous BEV makes the encoder run per sample.
    let prev = actor.encode_bev(&synthetic_observation(&p.config, 7, false)).expect("bev").expect("some");
    b.previous_bev = Some(PreviousBev { bev: prev, motion: Pose2::new(1.5, 0.0, 0.05) });
    let items = [BatchItem { obs: &a, targets: None }, BatchItem { obs: &b, targets: None }];
    let req = ActorRequest { action_logits: true, ..Default::default() };
    let out = actor.forward_batch(tok, &items, &req).expect("batch");
    let logits = out.action_logits.expect("logits");
    assert_eq!(logits.dims()[0], 3, "the paired item gives two rows");
    let one_a = host(actor.forward(tok, &a, &req).expect("a").action_logits.expect("logits"));
    let one_b = host(actor.forward(tok, &b, &req).expect("b").action_logits.expect("logits"));
    let d = max_abs_diff(&host(logits.clone().narrow(0, 0, 2)), &one_a);
    assert!(d < 1e-4, "paired rows differ by {d}");
    let d = max_abs_diff(&host(logits.narrow(0, 2, 1)), &one_b);
    assert!(d < 1e-4, "row with a previous BEV differs by {d}");
}

#[test]
fn batched_loss_gradients_reach_every_item() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let device = cpu_device().autodiff();
    let actor = Actor::new(p.config.clone(), p.special, 8, &device).expect("actor");
    let v = p.config.vocab;
    let a = synthetic_observation(&p.config, 1, false);
    let b = synthetic_observation(&p.config, 2, false);
    let (ta, tb) = (targets(v.scales, v.codes, 0, v), targets(v.scales, v.codes, 1, v));
    let full = |t: &[u32]| t.iter().copied().chain([v.end_id]).collect::<Vec<u32>>();
    let req = ActorRequest { action_logits: true, ..Default::default() };
    // The token embedding's gradient: the batched mean loss's equals the sum of the two single losses' halves.
    let grad = |loss: Tensor<1>| {
        let g = loss.backward();
        host(actor.vlm.text.embed_tokens.val().grad(&g).expect("embedding gradient"))
    };
    let items = [BatchItem { obs: &a, targets: Some(&ta) }, BatchItem { obs: &b, targets: Some(&tb) }];
    let out = actor.forward_batch(tok, &items, &req).expect("batch");
    let batched = grad(action_cross_entropy(out.action_logits.expect("logits"), &[full(&ta), full(&tb)]));
    let single = |o, t: &[u32]| {
        let r = ActorRequest { targets: Some(t.to_vec()), ..req.clone() };
        let out = actor.forward(tok, o, &r).expect("single");
        grad(action_cross_entropy(out.action_logits.expect("logits"), &[full(t)]).mul_scalar(0.5))
    };
    let (ga, gb) = (single(&a, &ta), single(&b, &tb));
    let sum: Vec<f32> = ga.iter().zip(&gb).map(|(x, y)| x + y).collect();
    let scale = sum.iter().map(|x| x.abs()).fold(0.0, f32::max);
    let d = max_abs_diff(&batched, &sum);
    assert!(scale > 0.0 && d < 1e-3 * scale, "batched embedding gradient differs by {d} (scale {scale})");
}
