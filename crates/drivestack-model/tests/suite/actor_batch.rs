//! The batched pass: row `i` of a batch equals the single-sample pass of item `i` (logits, hidden states, the BEV
//! map, with and without teacher forcing, with a shared or a per-sample BEV encoding), gradients flow from every
//! row; prompts of different text lengths are padded with masked tokens and still give each row its single pass
//! (forward and decoding), and items that padding cannot align are refused with a message that says so.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::bev::PreviousBev;
use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{action_cross_entropy, ActionDecoding, Actor, ActorRequest, BatchItem, EgoEncoding};
use drivestack_model::burn::tensor::Tensor;
use drivestack_model::cpu_device;
use drivestack_model::tokenizer::TextTokenizer;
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

/// Each row of the padded batch of `items` equals its single pass: teacher-forced action logits, and (without
/// targets) the greedy tail decoded from the batch's prefix with its log-probabilities.
fn padded_rows_match_singles(actor: &Actor, tok: &TextTokenizer, items: &[BatchItem<'_>], what: &str) {
    let req = ActorRequest { action_logits: true, ..Default::default() };
    let batch = host(actor.forward_batch(tok, items, &req).expect("padded batch").action_logits.expect("logits"));
    let per_row = batch.len() / items.len();
    for (k, it) in items.iter().enumerate() {
        let single_req = ActorRequest { targets: it.targets.map(<[u32]>::to_vec), ..req.clone() };
        let one = host(actor.forward(tok, it.obs, &single_req).expect("single").action_logits.expect("logits"));
        let d = max_abs_diff(&batch[k * per_row..(k + 1) * per_row], &one);
        assert!(d < 1e-4, "{what}: padded row {k}'s logits differ from its single pass by {d}");
    }
    if items.iter().all(|it| it.targets.is_none()) {
        let prepared = actor.prepare_batch(tok, items, &ActorRequest::default()).expect("prepare");
        let decoded = actor.decode_actions(&actor.prefill_prepared(&prepared), ActionDecoding::Greedy).expect("decode");
        for (k, it) in items.iter().enumerate() {
            let one = actor.decode_actions(&actor.prefill(tok, it.obs).expect("prefill"), ActionDecoding::Greedy);
            let one = one.expect("single decode");
            assert_eq!(decoded.tokens[k], one.tokens[0], "{what}: padded row {k} decodes another tail");
            let d = max_abs_diff(&decoded.logprobs[k], &one.logprobs[0]);
            assert!(d < 1e-4, "{what}: padded row {k}'s log-probabilities differ by {d}");
        }
    }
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
        // Prompts of different lengths: another command text (both encodings), other ego numbers (text).
        let mut d = synthetic_observation(&p.config, 4, false);
        d.command = DrivingCommand::Unknown;
        if ego == EgoEncoding::Text {
            d.ego.speed = 12.25;
            d.ego.history[0] = [-13.5, 0.25, 0.125];
        }
        let la = actor.layout(tok, &a, None).expect("layout").ids.len();
        let ld = actor.layout(tok, &d, None).expect("layout").ids.len();
        assert_ne!(la, ld, "{ego:?}: the two prompts tokenize to the same length");
        for (order, teacher) in [(false, false), (true, false), (false, true)] {
            let (first, second) = if order { (&d, &a) } else { (&a, &d) };
            let items = [
                BatchItem { obs: first, targets: teacher.then_some(tails[0].as_slice()) },
                BatchItem { obs: second, targets: teacher.then_some(tails[1].as_slice()) },
                BatchItem { obs: &c, targets: teacher.then_some(tails[2].as_slice()) },
            ];
            padded_rows_match_singles(
                &actor,
                tok,
                &items,
                &format!("{ego:?}, longer first {order}, teacher {teacher}"),
            );
        }
    }
}

#[test]
fn unalignable_layouts_and_empty_batches_are_refused() {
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
    let la = actor.layout(tok, &a, Some(&t)).expect("layout").ids.len();
    let lb = actor.layout(tok, &a, None).expect("layout").ids.len();
    assert!(err.to_string().contains(&format!("({lb} against {la} tokens)")), "{err}");
    // A bad item is named.
    let short = [v.scale_id(0)];
    let items = [BatchItem { obs: &a, targets: Some(&t) }, BatchItem { obs: &a, targets: Some(&short) }];
    let err = actor.forward_batch(tok, &items, &ActorRequest::default()).err().expect("refused");
    assert!(err.to_string().contains("batch item 1: an action tail has 1 ids"), "{err}");
    let err = actor.forward_batch(tok, &[], &ActorRequest::default()).err().expect("refused");
    assert!(err.to_string().contains("empty batch"), "{err}");
}

#[test]
fn batch_with_paired_item_and_previous_bev_matches_single_passes() {
    for ego in [EgoEncoding::Text, EgoEncoding::Embedding] {
        let mut p = preset("tiny").expect("tiny");
        p.config.ego = ego;
        let tok = p.tokenizer.as_ref().expect("tokenizer");
        let actor = Actor::new(p.config.clone(), p.special, 6, &cpu_device()).expect("actor");
        let a = synthetic_observation(&p.config, 1, true);
        let mut b = synthetic_observation(&p.config, 2, false);
        let mut c = synthetic_observation(&p.config, 3, true);
        if ego == EgoEncoding::Embedding {
            // Each item's ego embedding must reach its own rows (both rows of a paired item).
            b.ego.speed = 2.5;
            c.ego.speed = 14.0;
            c.ego.acceleration = [1.0, -0.5];
        }
        // A previous BEV makes the encoder run per sample.
        let prev = actor.encode_bev(&synthetic_observation(&p.config, 7, false)).expect("bev").expect("some");
        b.previous_bev = Some(PreviousBev { bev: prev, motion: Pose2::new(1.5, 0.0, 0.05) });
        let items = [
            BatchItem { obs: &a, targets: None },
            BatchItem { obs: &b, targets: None },
            BatchItem { obs: &c, targets: None },
        ];
        let req = ActorRequest { action_logits: true, camera_embeddings: true, ..Default::default() };
        let out = actor.forward_batch(tok, &items, &req).expect("batch");
        let logits = out.action_logits.expect("logits");
        assert_eq!(logits.dims()[0], 5, "two paired items and one single: five rows");
        assert_eq!(out.camera_embeddings.expect("cam").dims()[0], 5);
        assert_eq!(out.bev.expect("bev").dims()[0], 3, "one BEV map per item");
        let mut row = 0;
        for (k, o) in [&a, &b, &c].into_iter().enumerate() {
            let one = host(actor.forward(tok, o, &req).expect("single").action_logits.expect("logits"));
            let rows = if o.raster_front.is_some() { 2 } else { 1 };
            let d = max_abs_diff(&host(logits.clone().narrow(0, row, rows)), &one);
            assert!(d < 1e-4, "{ego:?}: item {k}'s rows differ from its single pass by {d}");
            row += rows;
        }
    }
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

#[test]
fn gradients_of_forked_replicas_sum_to_the_batch_gradient() {
    use drivestack_model::burn::module::Module;
    use drivestack_model::burn::optim::{GradientsAccumulator, GradientsParams};
    // What data-parallel training relies on: replicas made by `clone().fork()` keep the parameter ids, so their
    // gradients (each of its half of the batch mean) accumulate into the gradient of the whole batch.
    let mut p = preset("tiny").expect("tiny");
    p.config.ego = EgoEncoding::Embedding;
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let device = cpu_device().autodiff();
    let actor = Actor::new(p.config.clone(), p.special, 9, &device).expect("actor");
    let v = p.config.vocab;
    let obs: Vec<_> = (0..4).map(|k| synthetic_observation(&p.config, 20 + k, false)).collect();
    let tails: Vec<Vec<u32>> = (0..4).map(|k| targets(v.scales, v.codes, k, v)).collect();
    let full: Vec<Vec<u32>> = tails.iter().map(|t| t.iter().copied().chain([v.end_id]).collect()).collect();
    let req = ActorRequest { action_logits: true, ..Default::default() };
    let loss_of = |model: &Actor, range: std::ops::Range<usize>, share: f32| {
        let items: Vec<BatchItem> =
            range.clone().map(|k| BatchItem { obs: &obs[k], targets: Some(tails[k].as_slice()) }).collect();
        let out = model.forward_batch(tok, &items, &req).expect("forward");
        action_cross_entropy(out.action_logits.expect("logits"), &full[range]).mul_scalar(share)
    };
    let whole = GradientsParams::from_grads(loss_of(&actor, 0..4, 1.0).backward(), &actor);
    let mut acc = GradientsAccumulator::new();
    for range in [0..2, 2..4] {
        let replica = actor.clone().fork(&device);
        let g = GradientsParams::from_grads(loss_of(&replica, range, 0.5).backward(), &replica);
        acc.accumulate(&actor, g);
    }
    let summed = acc.grads();
    let ego = actor.ego_embed.as_ref().expect("ego embedding");
    for (name, id) in [("embedding", actor.vlm.text.embed_tokens.id), ("ego fc1", ego.fc1.weight.id)] {
        let a = host(whole.get::<2>(id).expect("whole gradient"));
        let b = host(summed.get::<2>(id).expect("accumulated gradient"));
        let scale = a.iter().map(|x| x.abs()).fold(0.0, f32::max);
        let d = max_abs_diff(&a, &b);
        assert!(scale > 0.0 && d < 1e-3 * scale, "{name}: accumulated gradient differs by {d} (scale {scale})");
    }
}
