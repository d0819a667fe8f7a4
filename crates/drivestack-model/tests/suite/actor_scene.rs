//! The actor on a rendered scene: the dense synthetic scene's cameras drawn by the rasterizer (photo style for
//! the real images, the teacher style for the paired raster image), calibrations fitted the way the renderer fits
//! them, the ego state from the scene — one paired forward pass and decoded candidates whose log-probabilities a
//! teacher-forced pass reproduces.

use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{ActionDecoding, Actor, ActorRequest, ChwImage, EgoState, Observation};
use drivestack_model::cpu_device;
use drivestack_raster::synthetic::dense_scene;
use drivestack_raster::{render_camera, CameraStyle};
use drivestack_tokenizer::grammar::{Allowed, Grammar};
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

#[test]
fn a_rendered_scene_runs_through_the_paired_pass() {
    let p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let (scene, map) = dense_scene();
    let cam = |n| scene.cameras.iter().find(|c| c.name == n).expect("camera").clone();
    let (fw, fh) = p.config.front_size;
    let front = cam(drivestack_scene::CameraName::F0);
    let real = render_camera(&scene, &map, &front, &CameraStyle::photo(), (fw, fh), 1);
    let raster = render_camera(&scene, &map, &front, &CameraStyle::teacher(), (fw, fh), 1);
    let (bw, bh) = p.config.bev.image_size;
    let bev_cams: Vec<_> = p.config.bev_cameras.iter().map(|&n| cam(n)).collect();
    let bev_images = bev_cams
        .iter()
        .map(|c| ChwImage::from_rgb(&render_camera(&scene, &map, c, &CameraStyle::photo(), (bw, bh), 1)));
    let obs = Observation {
        command: scene.current_frame().ego.driving_command,
        ego: EgoState::from_scene(&scene),
        front: ChwImage::from_rgb(&real),
        raster_front: Some(ChwImage::from_rgb(&raster)),
        bev_images: bev_images.collect(),
        bev_calibrations: bev_cams.iter().map(|c| c.fitted(bw, bh)).collect(),
        previous_bev: None,
    };
    assert_ne!(obs.front, *obs.raster_front.as_ref().expect("raster"));
    let actor = Actor::new(p.config.clone(), p.special, 1, &cpu_device()).expect("actor");
    let req = ActorRequest { action_logits: true, hidden: true, ..Default::default() };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    let logits = out.action_logits.expect("logits").into_data().try_to_vec::<f32>().expect("f32");
    assert!(logits.iter().all(|x| x.is_finite()));
    assert_eq!(out.hidden.expect("hidden").dims()[0], 2);
    let prefix = actor.prefill(tok, &obs).expect("prefill");
    let sampled = ActionDecoding::Sample { temperature: 1.0, seed: 3 };
    let ids = actor.decode_actions(&prefix, sampled).expect("decode");
    assert_eq!(ids.tokens.len(), 2);
    for row in &ids.tokens {
        assert_eq!(row.len(), TOKENS_PER_TRAJECTORY);
        p.config.vocab.from_ids(row).expect("grammatical");
    }
    // The same seed samples the same tails.
    let again = actor.decode_actions(&prefix, sampled).expect("decode");
    assert_eq!(ids, again);
    // Each sampled token's log-probability is what a teacher-forced pass over that tail gives it: the softmax over
    // the ids the grammar allows at that step (temperature 1).
    let grammar = Grammar::new(p.config.vocab);
    for row in 0..2 {
        let tail = &ids.tokens[row];
        let req = ActorRequest { action_logits: true, targets: Some(tail.clone()), ..Default::default() };
        let logits = actor.forward(tok, &obs, &req).expect("teacher forcing").action_logits.expect("logits");
        let [_, steps, v] = logits.dims();
        assert_eq!(steps, TOKENS_PER_TRAJECTORY + 1);
        let host = logits.into_data().try_to_vec::<f32>().expect("f32");
        for (step, &id) in tail.iter().enumerate() {
            let Some(Allowed::Scales(r) | Allowed::Codes(r)) = grammar.allowed_at(step) else { panic!("step {step}") };
            let at = (row * steps + step) * v;
            let allowed = &host[at + r.start as usize..at + r.end as usize];
            let mx = allowed.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
            let z: f64 = allowed.iter().map(|&x| (x as f64 - mx).exp()).sum();
            let want = host[at + id as usize] as f64 - mx - z.ln();
            let got = ids.logprobs[row][step] as f64;
            assert!((got - want).abs() < 1e-4, "row {row} step {step}: decoded {got}, teacher-forced {want}");
            assert!(got < 0.0);
        }
    }
    // Candidates forked from one row share its prompt: the first is that row's own sample (stream 0), the others
    // differ from it and from each other's streams, reproducibly.
    let cands = actor.decode_candidates(&prefix, 0, 4, sampled).expect("candidates");
    assert_eq!(cands.tokens.len(), 4);
    assert_eq!(cands.tokens[0], ids.tokens[0]);
    assert_eq!(cands.logprobs[0], ids.logprobs[0]);
    let distinct: std::collections::BTreeSet<&Vec<u32>> = cands.tokens.iter().collect();
    assert!(distinct.len() >= 2, "{:?}", cands.tokens);
    assert_eq!(actor.decode_candidates(&prefix, 0, 4, sampled).expect("again"), cands);
    assert!(actor.decode_candidates(&prefix, 2, 1, sampled).is_err(), "a prefix of 2 rows has no row 2");

    // Without the grammar the whole vocabulary is sampled: up to 2S + 1 tokens, the end token only last, and the
    // first token's log-probability is the unmasked softmax of the prompt's logits.
    let end = p.config.vocab.end_id;
    let free = actor.decode_candidates_with(&prefix, 0, 4, sampled, false).expect("unconstrained candidates");
    let first = prefix.logits.clone().narrow(0, 0, 1).into_data().try_to_vec::<f32>().expect("f32");
    let mx = first.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let lz = first.iter().map(|&x| (x as f64 - mx).exp()).sum::<f64>().ln();
    for (row, lp) in free.tokens.iter().zip(&free.logprobs) {
        assert!(!row.is_empty() && row.len() <= TOKENS_PER_TRAJECTORY + 1, "{row:?}");
        assert_eq!(row.len(), lp.len());
        assert!(row[..row.len() - 1].iter().all(|&id| id != end), "the end token stops a row: {row:?}");
        let want = first[row[0] as usize] as f64 - mx - lz;
        assert!((lp[0] as f64 - want).abs() < 1e-4, "{} vs {want}", lp[0]);
    }
    // An untrained actor over its whole vocabulary writes tokens the grammar would not have allowed.
    let grammatical = |row: &Vec<u32>| p.config.vocab.from_ids(&row[..row.len().min(TOKENS_PER_TRAJECTORY)]).is_ok();
    assert!(free.tokens.iter().any(|r| !grammatical(r)), "{:?}", free.tokens);
    assert_eq!(actor.decode_candidates_with(&prefix, 0, 4, sampled, true).expect("grammar on"), cands);
}
