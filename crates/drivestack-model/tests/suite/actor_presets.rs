//! Presets: shapes for every preset (the `paper` preset by configuration arithmetic only), the small actor's
//! forward shapes, Hugging Face checkpoints loading into the actor, and the bench records.

use drivestack_model::actor::bench::{run, synthetic_observation};
use drivestack_model::actor::presets::{preset, PRESETS};
use drivestack_model::actor::{ActionDecoding, Actor, ActorRequest, EgoEncoding};
use drivestack_model::checkpoint::write_random_checkpoint;
use drivestack_model::config::Qwen3VlConfig;
use drivestack_model::{cpu_device, StoreDtype, WeightMap};
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;
use drivestack_tokenizer::vocab::{Vocabulary, QWEN3_VL_BASE_VOCAB};

#[test]
fn the_paper_preset_adds_up() {
    let c = preset("paper").expect("paper").config;
    assert_eq!(c.vlm.text.hidden_size, 2560);
    assert_eq!(c.vlm.text.num_hidden_layers, 36);
    // 448 x 832 front image: 28 x 52 patches, 14 x 26 merged tokens (the paper's attention-map grid).
    assert_eq!(c.camera_grid(), [1, 28, 52]);
    assert_eq!(c.camera_tokens(), 14 * 26);
    // 64 x 64 BEV cells merged 2x2: 1024 tokens; DeepStack after decoder layers 0, 1, 2.
    assert_eq!(c.bev_tokens(), 1024);
    assert_eq!(c.deepstack_layers(), vec![0, 1, 2]);
    // The action tokens extend Qwen's tokenizer: 64 scales + 256 codes after 151,669 ids.
    assert_eq!(c.vocab.base, QWEN3_VL_BASE_VOCAB);
    assert_eq!(c.vlm.text.vocab_size, 151_669 + 320);
    // ResNet-50: stage widths 256 … 2048, strides 4 … 32, ~23.5 M conv parameters (no classifier).
    let b = &c.bev.backbone;
    assert_eq!((0..4).map(|s| b.stage_channels(s)).collect::<Vec<_>>(), vec![256, 512, 1024, 2048]);
    assert_eq!(b.stage_stride(3), 32);
    assert_eq!(b.stage_size(3, 544, 960), (17, 30));
    let mut r50 = b.clone();
    r50.out_stages.clear();
    let n = r50.num_params();
    assert!((23_400_000..23_600_000).contains(&n), "ResNet-50 convolutions: {n}");
    // The one-layer 256-d BEVFormer: a few million parameters on top of the backbone.
    let extra = c.bev.num_params() - b.num_params();
    assert!((1_000_000..3_000_000).contains(&extra), "{extra}");
    assert_eq!(c.bev.anchors * 2, c.bev.sca_points, "4 anchors x 2 points per pillar");
    assert_eq!(c.bev_cameras.len(), 8);
}

#[test]
fn the_bev_parameter_formula_matches_a_built_encoder() {
    use drivestack_model::actor::bev::BevEncoder;
    use drivestack_model::actor::init::Init;
    use drivestack_model::burn::module::Module;
    let device = cpu_device();
    for name in ["tiny", "small"] {
        let cfg = preset(name).expect(name).config;
        let enc = BevEncoder::new(&cfg.bev, &mut Init::new(0, &device)).expect("encoder");
        assert_eq!(enc.num_params(), cfg.bev.num_params(), "{name}");
        assert_eq!(enc.pillar_points, cfg.bev.pillar_points(), "{name}");
    }
}

#[test]
fn every_preset_validates_and_the_small_actor_runs() {
    for name in PRESETS {
        let p = preset(name).expect(name);
        p.config.validate().expect("valid");
        assert!(p.config.vocab.len() as usize <= p.config.vlm.text.vocab_size);
    }
    assert!(preset("huge").is_err());
    let p = preset("small").expect("small");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    // The trained tokenizer (at most 512 ids) plus the 320 action tokens, which encode to the layout's ids.
    assert!(p.config.vocab.base <= 512);
    assert_eq!(tok.vocab_size(), p.config.vocab.len() as usize);
    let v = p.config.vocab;
    assert_eq!(tok.encode("<scale_3><traj_255>").expect("encode"), vec![v.scale_id(3), v.code_id(255)]);
    let actor = Actor::new(p.config.clone(), p.special, 0, &cpu_device()).expect("small actor");
    let obs = synthetic_observation(&p.config, 3, false);
    let req = ActorRequest { action_logits: true, hidden: true, ..Default::default() };
    let out = actor.forward(tok, &obs, &req).expect("forward");
    assert_eq!(out.layout.camera.len(), 32);
    assert_eq!(out.layout.bev.len(), 64);
    assert_eq!(out.hidden.expect("hidden").dims(), [1, out.layout.ids.len(), 256]);
    assert_eq!(out.bev.expect("bev").dims(), [1, 256, 64]);
    // The small preset reads the ego state from one embedded token, the others from text.
    assert_eq!(p.config.ego, EgoEncoding::Embedding);
    let ego = out.layout.ego.expect("the small prompt has an ego token");
    assert_eq!(out.layout.ids[ego], p.special.ego);
    assert_eq!(preset("tiny").expect("tiny").config.ego, EgoEncoding::Text);
    assert_eq!(preset("paper").expect("paper").config.ego, EgoEncoding::Text);
}

#[test]
fn a_hugging_face_checkpoint_loads_into_the_actor() {
    let dir = tempfile::tempdir().expect("tempdir");
    let qcfg = Qwen3VlConfig::preset("tiny").expect("tiny");
    write_random_checkpoint(&qcfg, 5, dir.path(), StoreDtype::F32).expect("write");
    let mut p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.take().expect("tokenizer");
    // More action ids than the checkpoint's 256 rows: the embedding and head grow.
    // (The preset's tokenizer has its own 40 action tokens appended; the layout starts where they start.)
    p.config.vocab = Vocabulary { base: p.config.vocab.base, end_id: p.special.im_end, scales: 64, codes: 256 };
    let actor = Actor::from_pretrained(dir.path(), p.config.clone(), &tok, 1, &cpu_device()).expect("load");
    assert_eq!(actor.config.vlm.text.vocab_size, p.config.vocab.len() as usize);
    assert_eq!(actor.vlm.text.embed_tokens.dims(), [p.config.vocab.len() as usize, 64]);
    // The checkpoint's rows are kept.
    let w = WeightMap::load_dir(dir.path()).expect("weights");
    let stored = w.get("model.language_model.embed_tokens.weight", &[256, 64]).expect("embed");
    let loaded = actor.vlm.text.embed_tokens.val().narrow(0, 0, 256).into_data().try_to_vec::<f32>().expect("f32");
    assert_eq!(loaded, stored.data);
    assert!(actor.bev.is_some() && actor.bev_deepstack.len() == 2);
    let obs = synthetic_observation(&actor.config, 2, false);
    let prefix = actor.prefill(&tok, &obs).expect("prefill");
    let ids = actor.decode_actions(&prefix, ActionDecoding::Greedy).expect("decode").tokens;
    assert_eq!(ids[0].len(), TOKENS_PER_TRAJECTORY);
    let tail = actor.config.vocab.from_ids(&ids[0]).expect("a grammatical tail");
    assert!(tail.iter().all(|s| s.scale < 64 && s.code < 256));
}

#[test]
fn the_bench_reports_the_fig_s1_breakdown() {
    let records = run("tiny", 1).expect("bench");
    let names: Vec<&str> = records.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "actor_bev_encoder",
            "actor_vision_encoder",
            "actor_prefill",
            "actor_action_token",
            "actor_first_candidate",
            "actor_further_candidate"
        ]
    );
    // One timed run each (its one sample is the median).
    assert!(records.iter().all(|r| r.samples_ms.len() == 1 && r.samples_ms.iter().all(|&v| v > 0.0)));
    // A candidate is 2S - 1 decode steps: longer than one step.
    assert!(records[4].samples_ms[0] > records[3].samples_ms[0]);
}

/// The `small` preset's latency breakdown and one training step's time (run with `--ignored --nocapture`).
#[test]
#[ignore = "timing, prints numbers"]
fn small_bench_and_train_step() {
    use drivestack_model::actor::action_cross_entropy;
    use drivestack_model::burn::optim::{AdamConfig, GradientsParams};
    for r in run("small", 5).expect("bench") {
        let mut sorted = r.samples_ms.clone();
        sorted.sort_by(f64::total_cmp);
        eprintln!(
            "{} {:.2} ms (median of {} runs, min {:.2})",
            r.name,
            sorted[sorted.len() / 2],
            sorted.len(),
            sorted[0]
        );
    }
    let p = preset("small").expect("small");
    let tok = p.tokenizer.as_ref().expect("tokenizer");
    let mut actor = Actor::new(p.config.clone(), p.special, 0, &cpu_device().autodiff()).expect("actor");
    let obs = synthetic_observation(&p.config, 1, true);
    let v = p.config.vocab;
    let target: Vec<u32> =
        (0..TOKENS_PER_TRAJECTORY as u32).map(|j| if j % 2 == 0 { v.scale_id(j) } else { v.code_id(j) }).collect();
    let mut full = target.clone();
    full.push(v.end_id);
    let req = ActorRequest { targets: Some(target), action_logits: true, ..Default::default() };
    let mut optim = AdamConfig::new().init();
    for step in 0..4 {
        let t = std::time::Instant::now();
        let out = actor.forward(tok, &obs, &req).expect("forward");
        let loss = action_cross_entropy(out.action_logits.expect("logits"), &[full.clone(), full.clone()]);
        let grads = GradientsParams::from_grads(loss.backward(), &actor);
        actor = optim.step(1e-3, actor, grads);
        eprintln!("small paired train step {step}: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
}

#[test]
fn the_reference_checkpoint_loads_into_the_actor_unchanged() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/reference/qwen3vl-tiny/model");
    let mut p = preset("tiny").expect("tiny");
    let tok = p.tokenizer.take().expect("tokenizer");
    let actor = Actor::from_pretrained(&dir, p.config.clone(), &tok, 2, &cpu_device()).expect("load");
    // 256 rows hold the tiny layout (200 ids): nothing is appended, every checkpoint tensor is kept bit for bit.
    assert_eq!(actor.config.vlm.text.vocab_size, 256);
    let w = WeightMap::load_dir(&dir).expect("weights");
    let exported: std::collections::BTreeMap<String, Vec<f32>> =
        actor.vlm.export().into_iter().map(|(n, t)| (n, t.data)).collect();
    let mut compared = 0;
    for (name, t) in w.iter() {
        assert_eq!(exported.get(name), Some(&t.data), "{name}");
        compared += 1;
    }
    assert_eq!(compared, 104);
}

#[test]
fn tokenizer_training_is_deterministic() {
    let a = drivestack_model::actor::prompt::train_tokenizer(160).expect("train").to_json().expect("json");
    let b = drivestack_model::actor::prompt::train_tokenizer(160).expect("train").to_json().expect("json");
    assert_eq!(a, b);
    let t = drivestack_model::actor::prompt::train_tokenizer(160).expect("train");
    assert!(t.vocab_size() <= 160 && t.vocab_size() > 100, "{}", t.vocab_size());
    // Merges shorten the text (19 non-space characters), more with a larger vocabulary; every marker is one id.
    let small = t.encode("Command: go straight.").expect("encode");
    assert!(small.len() < 19, "{small:?}");
    let big = drivestack_model::actor::prompt::train_tokenizer(512).expect("train");
    let ids = big.encode("Command: go straight.").expect("encode");
    assert!(ids.len() <= 6 && ids.len() < small.len(), "{ids:?} vs {small:?}");
    assert_eq!(t.encode("<|image_pad|><|im_end|>").expect("encode").len(), 2);
}
