//! The tiny actor's forward pass: shapes, the sequence layout and its MRoPE positions, the ablation modes and the
//! DeepStack switch, attention outputs, and the paired (real, raster) pass.

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::presets::{preset, ActorPreset};
use drivestack_model::actor::{Actor, ActorRequest, BevMode, EgoEncoding};
use drivestack_model::burn::tensor::Tensor;
use drivestack_model::cpu_device;
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

fn tiny(mode: BevMode, ego: EgoEncoding) -> (ActorPreset, Actor) {
    let mut p = preset("tiny").expect("tiny");
    p.config.mode = mode;
    p.config.ego = ego;
    let actor = Actor::new(p.config.clone(), p.special, 3, &cpu_device()).expect("actor");
    (p, actor)
}

fn targets(p: &ActorPreset) -> Vec<u32> {
    let v = p.config.vocab;
    (0..TOKENS_PER_TRAJECTORY as u32)
        .map(|j| if j % 2 == 0 { v.scale_id(j % v.scales) } else { v.code_id(3 * j % v.codes) })
        .collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn outputs_have_the_requested_shapes_and_nothing_else() {
    let (p, actor) = tiny(BevMode::DeepStack, EgoEncoding::Text);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let obs = synthetic_observation(&p.config, 1, false);
    let t = targets(&p);
    let req = ActorRequest {
        targets: Some(t.clone()),
        action_logits: true,
        hidden: true,
        attention_layers: vec![0, 2],
        camera_embeddings: true,
        ..Default::default()
    };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    let lay = &out.layout;
    let l = lay.ids.len();
    let v = p.config.vlm.text.vocab_size;
    let d = p.config.vlm.text.hidden_size;
    assert_eq!(lay.camera.len(), 8, "128x64 front image: 4x8 patches, 2x4 tokens");
    assert_eq!(lay.bev.len(), 16, "8x8 BEV merged 2x2");
    assert_eq!(lay.tail.len(), TOKENS_PER_TRAJECTORY + 1);
    assert_eq!(lay.tail.end, l);
    assert_eq!(&lay.ids[lay.tail.start..lay.tail.end - 1], t.as_slice());
    assert_eq!(lay.ids[l - 1], p.config.vocab.end_id);
    assert!(lay.camera.end < lay.bev.start);
    assert_eq!(out.action_logits.as_ref().expect("logits").dims(), [1, TOKENS_PER_TRAJECTORY + 1, v]);
    assert_eq!(out.hidden.as_ref().expect("hidden").dims(), [1, l, d]);
    assert_eq!(out.env_positions, lay.camera.clone().chain(lay.bev.clone()).collect::<Vec<_>>());
    assert_eq!(out.camera_embeddings.as_ref().expect("cam").dims(), [1, 8, d]);
    assert_eq!(out.bev.as_ref().expect("bev").dims(), [1, 64, 32]);
    assert_eq!(out.attention.len(), 2);
    for a in &out.attention {
        assert_eq!(a.probs.dims(), [1, 4, TOKENS_PER_TRAJECTORY + 1, l]);
        // Every row sums to one over all keys.
        let sums = host(a.probs.clone().sum_dim(3));
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-4), "{sums:?}");
        // The camera slice is the camera-token keys.
        assert_eq!(a.camera, lay.camera);
        let slice = host(a.camera_probs());
        let full = host(a.probs.clone());
        let (q, n) = (TOKENS_PER_TRAJECTORY + 1, lay.camera.len());
        for h in 0..4 {
            for qi in 0..q {
                for k in 0..n {
                    assert_eq!(slice[(h * q + qi) * n + k], full[(h * q + qi) * l + lay.camera.start + k]);
                }
            }
        }
        // Causality: an action query at tail position i puts no mass on later keys.
        let row0 = &full[..l];
        assert!(row0[lay.tail.start..].iter().all(|&x| x == 0.0));
    }
    // Nothing requested: nothing returned.
    let bare = actor.forward(tok, &obs, &ActorRequest::default()).expect("forward");
    assert!(bare.action_logits.is_none() && bare.hidden.is_none() && bare.camera_embeddings.is_none());
    assert!(bare.attention.is_empty());
    // No targets: the logits of the last prompt position.
    let next = actor.forward(tok, &obs, &ActorRequest { action_logits: true, ..Default::default() }).expect("forward");
    assert_eq!(next.action_logits.expect("logits").dims(), [1, 1, v]);
    assert!(actor.forward(tok, &obs, &ActorRequest { attention_layers: vec![3], ..Default::default() }).is_err());
}

#[test]
fn bev_positions_follow_the_mrope_rules() {
    let (p, actor) = tiny(BevMode::DeepStack, EgoEncoding::Text);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let obs = synthetic_observation(&p.config, 1, false);
    let out = actor.forward(tok, &obs, &ActorRequest::default()).expect("forward");
    let (lay, ids) = (&out.layout, &out.positions.ids);
    let s = lay.bev.start;
    // The text position before the BEV run is s - 1 on all axes; the run starts at t0 = position(s - 1) + 1.
    let t0 = ids[0][0][s - 1] + 1;
    assert_eq!((ids[1][0][s - 1], ids[2][0][s - 1]), (t0 - 1, t0 - 1));
    for k in 0..lay.bev.len() {
        let (r, c) = (k / 4, k % 4);
        assert_eq!(ids[0][0][s + k], t0, "t is constant over the BEV run");
        assert_eq!(ids[1][0][s + k], t0 + r as i64, "h follows the merged BEV row");
        assert_eq!(ids[2][0][s + k], t0 + c as i64, "w follows the merged BEV column");
    }
    // After the run (vision_end), text resumes at max + 1 = t0 + 4.
    let e = lay.bev.end;
    assert_eq!(ids[0][0][e], t0 + 4);
    // The camera run: 2 x 4 merged grid.
    let cs = lay.camera.start;
    let c0 = ids[0][0][cs];
    assert_eq!(ids[1][0][cs + 7], c0 + 1);
    assert_eq!(ids[2][0][cs + 7], c0 + 3);
}

#[test]
fn deepstack_and_the_ablation_modes_change_the_logits() {
    let (p, actor) = tiny(BevMode::DeepStack, EgoEncoding::Text);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let obs = synthetic_observation(&p.config, 2, false);
    let req = ActorRequest { targets: Some(targets(&p)), action_logits: true, ..Default::default() };
    let with = host(actor.forward(tok, &obs, &req).expect("fwd").action_logits.expect("logits"));
    let off = ActorRequest { no_deepstack: true, ..req.clone() };
    let without = host(actor.forward(tok, &obs, &off).expect("fwd").action_logits.expect("logits"));
    assert!(max_abs_diff(&with, &without) > 1e-3, "switching DeepStack off changes the logits");
    // BEV as input only: same weights for the shared parts (same seed), no BEV DeepStack memory.
    let (_, input_only) = tiny(BevMode::InputOnly, EgoEncoding::Text);
    assert!(input_only.bev_deepstack.is_empty());
    let io = host(input_only.forward(tok, &obs, &req).expect("fwd").action_logits.expect("logits"));
    assert!(max_abs_diff(&with, &io) > 1e-3, "BEV DeepStack memory changes the logits");
    // Without DeepStack, the two BEV modes compute the same thing (the BEV DeepStack projections are unused).
    let io_off = host(input_only.forward(tok, &obs, &off).expect("fwd").action_logits.expect("logits"));
    assert!(max_abs_diff(&without, &io_off) < 1e-5);
    // No BEV: no BEV tokens and no encoder.
    let (_, nobev) = tiny(BevMode::NoBev, EgoEncoding::Text);
    assert!(nobev.bev.is_none() && nobev.bev_merger.is_none());
    let o = nobev.forward(tok, &obs, &req).expect("fwd");
    assert!(o.layout.bev.is_empty() && o.bev.is_none());
    // The BEV images matter in the BEV modes only.
    let mut other = obs.clone();
    other.bev_images[1].data.iter_mut().for_each(|x| *x = 255 - *x);
    let changed = host(actor.forward(tok, &other, &req).expect("fwd").action_logits.expect("logits"));
    assert!(max_abs_diff(&with, &changed) > 1e-4, "the BEV branch reaches the logits");
    let a = host(nobev.forward(tok, &obs, &req).expect("fwd").action_logits.expect("logits"));
    let b = host(nobev.forward(tok, &other, &req).expect("fwd").action_logits.expect("logits"));
    assert_eq!(a, b);
}

#[test]
fn the_ego_embedding_mode_has_one_ego_token() {
    let (p, actor) = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let obs = synthetic_observation(&p.config, 4, false);
    let req = ActorRequest { action_logits: true, ..Default::default() };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    let pos = out.layout.ego.expect("ego token");
    assert_eq!(out.layout.ids[pos], p.special.ego);
    let a = host(out.action_logits.expect("logits"));
    let mut faster = obs.clone();
    faster.ego.speed = 15.0;
    let out2 = actor.forward(tok, &faster, &req).expect("forward");
    assert_eq!(out2.layout.ids, out.layout.ids, "the ego state is not in the text");
    assert!(max_abs_diff(&a, &host(out2.action_logits.expect("logits"))) > 1e-4);
    // In text mode the speed is in the ids.
    let (_, text_actor) = tiny(BevMode::DeepStack, EgoEncoding::Text);
    let t1 = text_actor.layout(tok, &obs, None).expect("layout");
    let t2 = text_actor.layout(tok, &faster, None).expect("layout");
    assert!(t1.ego.is_none());
    assert_ne!(t1.ids, t2.ids);
}

#[test]
fn the_paired_pass_shares_everything_but_the_front_image() {
    let (p, actor) = tiny(BevMode::DeepStack, EgoEncoding::Text);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let paired = synthetic_observation(&p.config, 5, true);
    let mut single = paired.clone();
    single.raster_front = None;
    let req =
        ActorRequest { targets: Some(targets(&p)), action_logits: true, camera_embeddings: true, ..Default::default() };
    let two = actor.forward(tok, &paired, &req).expect("paired");
    let one = actor.forward(tok, &single, &req).expect("single");
    let v = p.config.vlm.text.vocab_size;
    let lg2 = two.action_logits.expect("logits");
    assert_eq!(lg2.dims(), [2, TOKENS_PER_TRAJECTORY + 1, v]);
    let row0 = host(lg2.clone().narrow(0, 0, 1));
    let row1 = host(lg2.narrow(0, 1, 1));
    let lg1 = host(one.action_logits.expect("logits"));
    assert!(max_abs_diff(&row0, &lg1) < 1e-4, "row 0 of the pair is the single pass");
    assert!(max_abs_diff(&row0, &row1) > 1e-4, "the raster image changes row 1");
    assert_eq!(two.bev.expect("bev").dims()[0], 1, "one BEV for the pair");
    assert_eq!(two.camera_embeddings.expect("cam").dims()[0], 2);
}
