//! The actor on a rendered scene: the dense synthetic scene's cameras drawn by the rasterizer (photo style for
//! the real images, the teacher style for the paired raster image), calibrations fitted the way the renderer fits
//! them, the ego state from the scene — one paired forward pass and one decoded candidate.

use drivestack_model::actor::presets::preset;
use drivestack_model::actor::{ActionDecoding, Actor, ActorRequest, ChwImage, EgoState, Observation};
use drivestack_model::cpu_device;
use drivestack_raster::synthetic::dense_scene;
use drivestack_raster::{render_camera, CameraStyle};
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
    let ids = actor.decode_actions(&prefix, ActionDecoding::Sample { temperature: 1.0, seed: 3 }).expect("decode");
    assert_eq!(ids.len(), 2);
    for row in &ids {
        assert_eq!(row.len(), TOKENS_PER_TRAJECTORY);
        p.config.vocab.from_ids(row).expect("grammatical");
    }
    // The same seed samples the same tails.
    let again = actor.decode_actions(&prefix, ActionDecoding::Sample { temperature: 1.0, seed: 3 }).expect("decode");
    assert_eq!(ids, again);
}
