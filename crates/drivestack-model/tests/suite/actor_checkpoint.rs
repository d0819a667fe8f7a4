//! Whole-actor checkpoints: the `tiny` actor in every BEV mode and ego encoding saves and loads back to
//! bit-identical logits and an equal configuration, a trained actor round-trips, the Qwen3-VL part stays a
//! Hugging Face checkpoint, and broken directories fail with errors that name the file and the field.

use std::collections::BTreeMap;
use std::path::Path;

use drivestack_model::actor::bench::synthetic_observation;
use drivestack_model::actor::checkpoint::{
    is_actor_checkpoint, load_tokenizer, ACTOR_JSON, ACTOR_TENSORS, TOKENIZER_JSON,
};
use drivestack_model::actor::presets::{preset, ActorPreset};
use drivestack_model::actor::{action_cross_entropy, Actor, ActorRequest, BevMode, EgoEncoding};
use drivestack_model::burn::module::Module;
use drivestack_model::burn::optim::{AdamConfig, GradientsParams};
use drivestack_model::weights::{read_safetensors, write_safetensors};
use drivestack_model::{cpu_device, HostTensor, Qwen3Vl, StoreDtype};
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

const MODES: [BevMode; 3] = [BevMode::NoBev, BevMode::InputOnly, BevMode::DeepStack];
const EGOS: [EgoEncoding; 2] = [EgoEncoding::Text, EgoEncoding::Embedding];

fn tiny(mode: BevMode, ego: EgoEncoding) -> ActorPreset {
    let mut p = preset("tiny").expect("tiny");
    p.config.mode = mode;
    p.config.ego = ego;
    p
}

fn targets(p: &ActorPreset) -> Vec<u32> {
    let v = p.config.vocab;
    (0..TOKENS_PER_TRAJECTORY as u32)
        .map(|j| if j % 2 == 0 { v.scale_id(j % v.scales) } else { v.code_id(5 * j % v.codes) })
        .collect()
}

/// The bits of the teacher-forced action logits of one synthetic observation.
fn logit_bits(p: &ActorPreset, actor: &Actor) -> Vec<u32> {
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let obs = synthetic_observation(&p.config, 5, false);
    let req = ActorRequest { targets: Some(targets(p)), action_logits: true, ..Default::default() };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    let logits = out.action_logits.expect("logits").into_data().try_to_vec::<f32>().expect("f32");
    logits.iter().map(|x| x.to_bits()).collect()
}

fn load_err(dir: &Path) -> String {
    match Actor::load_dir(dir, &cpu_device()) {
        Ok(_) => panic!("loading {} should fail", dir.display()),
        Err(e) => e.to_string(),
    }
}

fn rewrite_tensors(dir: &Path, edit: impl FnOnce(&mut BTreeMap<String, HostTensor>)) {
    let path = dir.join(ACTOR_TENSORS);
    let mut t = read_safetensors(&path).expect("read");
    edit(&mut t);
    write_safetensors(&path, &t, StoreDtype::F32).expect("write");
}

fn rewrite_json(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(ACTOR_JSON);
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    edit(&mut v);
    std::fs::write(&path, serde_json::to_string(&v).expect("json")).expect("write");
}

#[test]
fn every_mode_and_ego_encoding_round_trips_bit_identically() {
    for mode in MODES {
        for ego in EGOS {
            let p = tiny(mode, ego);
            let actor = Actor::new(p.config.clone(), p.special, 21, &cpu_device()).expect("actor");
            let dir = tempfile::tempdir().expect("tempdir");
            actor.save_dir(dir.path()).expect("save");
            assert!(is_actor_checkpoint(dir.path()));
            let loaded = Actor::load_dir(dir.path(), &cpu_device()).expect("load");
            assert_eq!(loaded.config, actor.config, "{mode:?} {ego:?}: configuration");
            assert_eq!(loaded.special, actor.special, "{mode:?} {ego:?}: special ids");
            assert_eq!(logit_bits(&p, &loaded), logit_bits(&p, &actor), "{mode:?} {ego:?}: logits");

            // Which parts exist follows the mode and the encoding, and every stored tensor is a parameter.
            let stored = read_safetensors(&dir.path().join(ACTOR_TENSORS)).expect("read");
            assert_eq!(stored.contains_key("bev.backbone.stem.weight"), mode.has_bev_tokens(), "{mode:?}");
            assert_eq!(stored.contains_key("bev_merger.fc1.weight"), mode.has_bev_tokens(), "{mode:?}");
            assert_eq!(stored.contains_key("bev_deepstack.0.fc1.weight"), mode == BevMode::DeepStack, "{mode:?}");
            assert_eq!(stored.contains_key("ego_embed.fc2.bias"), ego == EgoEncoding::Embedding, "{ego:?}");
            assert!(stored.keys().all(|k| !k.starts_with("vlm")), "the Qwen3-VL part is in model.safetensors");
            let count: usize = stored.values().map(|t| t.data.len()).sum();
            assert_eq!(count + actor.vlm.num_params(), actor.num_params(), "{mode:?} {ego:?}: parameter count");

            // Saving the loaded actor writes the same bytes.
            let again = tempfile::tempdir().expect("tempdir");
            loaded.save_dir(again.path()).expect("save again");
            for f in ["model.safetensors", ACTOR_TENSORS, ACTOR_JSON, "config.json"] {
                let a = std::fs::read(dir.path().join(f)).expect("read");
                let b = std::fs::read(again.path().join(f)).expect("read");
                assert!(a == b, "{mode:?} {ego:?}: {f} differs after a round trip");
            }
        }
    }
}

#[test]
fn the_names_follow_the_module_paths_and_shapes_the_parameters() {
    let p = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    let actor = Actor::new(p.config.clone(), p.special, 2, &cpu_device()).expect("actor");
    let t = actor.export_actor_tensors().expect("export");
    let d = p.config.vlm.text.hidden_size;
    let c = p.config.bev.dim();
    assert_eq!(t["bev.backbone.stem.weight"].shape, vec![8, 3, 7, 7]);
    assert_eq!(t["bev.backbone.stages.1.0.conv2.weight"].shape, vec![8, 8, 3, 3]);
    assert_eq!(t["bev.queries"].shape, vec![p.config.bev.bev_h * p.config.bev.bev_w, c]);
    assert_eq!(t["bev_deepstack.0.fc1.weight"].shape, vec![4 * c, 4 * c], "Dense weights are [in, out]");
    assert_eq!(t["bev_deepstack.0.fc2.weight"].shape, vec![4 * c, d]);
    assert_eq!(t["ego_embed.fc2.bias"].shape, vec![d]);
    let deepstack = p.config.deepstack_layers().len();
    assert!(t.contains_key(&format!("bev_deepstack.{}.norm.weight", deepstack - 1)));
    assert!(!t.contains_key(&format!("bev_deepstack.{deepstack}.norm.weight")));
}

/// Tied (the head is the embedding) and untied (its own head, stored as Hugging Face's `lm_head.weight`).
#[test]
fn a_trained_actor_round_trips() {
    for tied in [true, false] {
        trained_round_trip(tied);
    }
}

fn trained_round_trip(tied: bool) {
    let mut p = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    p.config.vlm.tie_word_embeddings = tied;
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let device = cpu_device().autodiff();
    let actor = Actor::new(p.config.clone(), p.special, 4, &device).expect("actor");
    let obs = synthetic_observation(&p.config, 6, false);
    let mut full = targets(&p);
    full.push(p.config.vocab.end_id);
    let req = ActorRequest { targets: Some(targets(&p)), action_logits: true, ..Default::default() };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    let loss = action_cross_entropy(out.action_logits.expect("logits"), std::slice::from_ref(&full));
    let grads = GradientsParams::from_grads(loss.backward(), &actor);
    let mut optim = AdamConfig::new().init();
    let trained = optim.step(1e-2, actor, grads).valid();

    let dir = tempfile::tempdir().expect("tempdir");
    trained.save_dir(dir.path()).expect("save");
    let loaded = Actor::load_dir(dir.path(), &cpu_device()).expect("load");
    assert_eq!(loaded.config, trained.config);
    let want = logit_bits(&p, &trained);
    assert_eq!(logit_bits(&p, &loaded), want);
    // The step changed the weights, so the round trip did carry trained values.
    let fresh = Actor::new(p.config.clone(), p.special, 4, &cpu_device()).expect("fresh");
    assert_ne!(logit_bits(&p, &fresh), want, "one Adam step changes the logits");
    let stored = read_safetensors(&dir.path().join(ACTOR_TENSORS)).expect("read");
    let fresh_t = fresh.export_actor_tensors().expect("export");
    assert_ne!(stored["ego_embed.fc1.weight"].data, fresh_t["ego_embed.fc1.weight"].data);
    // A tied head is the embedding, trained as one matrix; an untied one is its own; either way the Hugging Face
    // files carry it.
    assert_eq!(trained.vlm.text.lm_head.is_none(), tied);
    assert_eq!(loaded.vlm.text.lm_head.is_none(), tied);
    assert!(!stored.keys().any(|k| k.starts_with("vlm.")), "no Qwen3-VL tensor in the actor file");
}

#[test]
fn the_qwen3_vl_part_is_a_hugging_face_checkpoint_and_the_tokenizer_is_optional() {
    let p = tiny(BevMode::InputOnly, EgoEncoding::Text);
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let actor = Actor::new(p.config.clone(), p.special, 8, &cpu_device()).expect("actor");
    let dir = tempfile::tempdir().expect("tempdir");
    actor.save_dir(dir.path()).expect("save");
    assert!(load_tokenizer(dir.path()).expect("no tokenizer").is_none());
    let vlm = Qwen3Vl::load_dir(dir.path(), &cpu_device()).expect("Hugging Face layout");
    assert_eq!(vlm.config, actor.config.vlm);
    assert_eq!(vlm.export(), actor.vlm.export());

    actor.save_dir_with(dir.path(), Some(tok)).expect("save with tokenizer");
    assert!(dir.path().join(TOKENIZER_JSON).is_file());
    let back = load_tokenizer(dir.path()).expect("read").expect("tokenizer present");
    let text = "<|im_start|>user\ngo straight at 8.0 m/s<|im_end|>";
    assert_eq!(back.encode(text).expect("encode"), tok.encode(text).expect("encode"));
    assert_eq!(back.vocab_size(), tok.vocab_size());
}

#[test]
fn broken_checkpoints_fail_with_errors_that_name_the_file_and_the_field() {
    let p = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    let actor = Actor::new(p.config.clone(), p.special, 9, &cpu_device()).expect("actor");
    let d = p.config.vlm.text.hidden_size;
    let fresh = || {
        let dir = tempfile::tempdir().expect("tempdir");
        actor.save_dir(dir.path()).expect("save");
        dir
    };

    let dir = fresh();
    rewrite_tensors(dir.path(), |t| {
        t.remove("bev_deepstack.0.fc1.weight");
    });
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_TENSORS) && e.contains("`bev_deepstack.0.fc1.weight` is missing"), "{e}");

    let dir = fresh();
    rewrite_tensors(dir.path(), |t| {
        let b = t.get_mut("ego_embed.fc2.bias").expect("present");
        b.shape = vec![1, d];
    });
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_TENSORS), "{e}");
    assert!(e.contains(&format!("`ego_embed.fc2.bias`: expected shape [{d}], found [1, {d}]")), "{e}");

    let dir = fresh();
    rewrite_tensors(dir.path(), |t| {
        t.insert("bev.extra.weight".into(), HostTensor::new(vec![2], vec![1.0, 2.0]));
    });
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_TENSORS) && e.contains("unknown") && e.contains("bev.extra.weight"), "{e}");

    let dir = fresh();
    rewrite_json(dir.path(), |v| v["version"] = serde_json::json!(2));
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_JSON) && e.contains("version") && e.contains("unsupported version 2"), "{e}");

    let dir = fresh();
    rewrite_json(dir.path(), |v| v["format"] = serde_json::json!("something-else"));
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_JSON) && e.contains("format") && e.contains("something-else"), "{e}");

    let dir = fresh();
    rewrite_json(dir.path(), |v| v["front_size"] = serde_json::json!([100, 64]));
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_JSON) && e.contains("front size"), "{e}");

    let dir = fresh();
    rewrite_json(dir.path(), |v| {
        v.as_object_mut().expect("object").remove("bev_cameras");
    });
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_JSON) && e.contains("bev_cameras"), "{e}");

    let dir = fresh();
    std::fs::remove_file(dir.path().join(ACTOR_JSON)).expect("remove");
    assert!(!is_actor_checkpoint(dir.path()));
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_JSON), "{e}");

    let dir = fresh();
    std::fs::remove_file(dir.path().join(ACTOR_TENSORS)).expect("remove");
    let e = load_err(dir.path());
    assert!(e.contains(ACTOR_TENSORS), "{e}");

    let dir = fresh();
    let vlm_path = dir.path().join("model.safetensors");
    let mut vlm = read_safetensors(&vlm_path).expect("read");
    vlm.remove("model.language_model.norm.weight");
    write_safetensors(&vlm_path, &vlm, StoreDtype::F32).expect("write");
    let e = load_err(dir.path());
    assert!(e.contains("model.safetensors") && e.contains("model.language_model.norm.weight"), "{e}");
}

#[test]
fn the_bev_semantic_head_round_trips_and_leaves_the_other_weights_as_they_were() {
    use drivestack_model::actor::BevSemantic;
    let plain = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    let mut p = tiny(BevMode::DeepStack, EgoEncoding::Embedding);
    p.config.bev_semantic = Some(BevSemantic { channels: 7, sub: 2 });
    let with = Actor::new(p.config.clone(), p.special, 21, &cpu_device()).expect("actor");
    let without = Actor::new(plain.config.clone(), plain.special, 21, &cpu_device()).expect("actor");
    // The head is drawn last: everything else, and so the logits, is what the actor without it has.
    assert_eq!(logit_bits(&p, &with), logit_bits(&plain, &without));
    let dir = tempfile::tempdir().expect("tempdir");
    with.save_dir(dir.path()).expect("save");
    let stored = read_safetensors(&dir.path().join(ACTOR_TENSORS)).expect("read");
    assert_eq!(stored["bev_semantic.weight"].shape, vec![p.config.bev.dim(), 7 * 2 * 2]);
    let loaded = Actor::load_dir(dir.path(), &cpu_device()).expect("load");
    assert_eq!(loaded.config.bev_semantic, Some(BevSemantic { channels: 7, sub: 2 }));
    let host =
        |a: &Actor| a.bev_semantic.as_ref().expect("a head").weight.val().into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(host(&loaded), host(&with));
    // A file without the field (written before the head existed) loads as an actor without a head.
    let old = tempfile::tempdir().expect("tempdir");
    without.save_dir(old.path()).expect("save");
    let text = std::fs::read_to_string(old.path().join(ACTOR_JSON)).expect("read");
    assert!(!text.contains("bev_semantic"), "no head, no field");
    assert!(Actor::load_dir(old.path(), &cpu_device()).expect("load").bev_semantic.is_none());
    // A head on an actor without a BEV branch is refused.
    let mut bad = tiny(BevMode::NoBev, EgoEncoding::Embedding);
    bad.config.bev_semantic = Some(BevSemantic { channels: 7, sub: 2 });
    assert!(bad.config.validate().unwrap_err().to_string().contains("bev_semantic"));
}
