//! Checkpoint loading and saving: round trips, prefix-stripped names, errors, bf16, and tiny checkpoints of
//! shapes the reference does not cover (other head counts and taps, an untied head, several images, text after
//! the images).

use std::collections::BTreeMap;

use crate::common::*;
use drivestack_model::checkpoint::{random_weights, save_dir, save_tensors, write_random_checkpoint};
use drivestack_model::generate::{generate, generate_recompute, GenerateConfig, Sampler, Sampling};
use drivestack_model::weights::{read_safetensors, round_bf16};
use drivestack_model::{cpu_device, HostTensor, ModelInputs, Qwen3Vl, Qwen3VlConfig, StoreDtype, Trace, WeightMap};

fn logits(model: &Qwen3Vl, inputs: &ModelInputs) -> HostTensor {
    HostTensor::from_tensor(model.forward(inputs, None, None).expect("forward").logits)
}

#[test]
fn save_load_round_trip_is_exact_and_keeps_the_layout() {
    let r = reference();
    let dev = cpu_device();
    let model = Qwen3Vl::load_dir(&reference_dir().join("model"), &dev).expect("load");
    let dir = tempfile::tempdir().expect("tmp");
    save_dir(&model, dir.path(), StoreDtype::F32).expect("save");
    let orig = read_safetensors(&reference_dir().join("model/model.safetensors")).expect("orig");
    let saved = read_safetensors(&dir.path().join("model.safetensors")).expect("saved");
    assert_eq!(orig.keys().collect::<Vec<_>>(), saved.keys().collect::<Vec<_>>());
    for (k, t) in &orig {
        assert_eq!(&saved[k], t, "{k}");
    }
    let back = Qwen3Vl::load_dir(dir.path(), &dev).expect("reload");
    assert_eq!(back.config, model.config);
    let inputs = reference_inputs(&r);
    assert_eq!(logits(&back, &inputs), logits(&model, &inputs));
}

#[test]
fn prefix_stripped_exports_load_to_the_same_model() {
    let r = reference();
    let dev = cpu_device();
    let config = Qwen3VlConfig::from_file(&reference_dir().join("model/config.json")).expect("config");
    let orig = read_safetensors(&reference_dir().join("model/model.safetensors")).expect("orig");
    let stripped: BTreeMap<String, HostTensor> = orig
        .iter()
        .map(|(k, t)| {
            let k = k.replace("model.visual.", "visual.").replace("model.language_model.", "model.");
            (k, t.clone())
        })
        .collect();
    assert!(stripped.contains_key("model.layers.0.mlp.up_proj.weight"));
    let model =
        Qwen3Vl::from_weights(config.clone(), &WeightMap::from_stored(stripped).expect("map"), &dev).expect("load");
    let reference = Qwen3Vl::load_dir(&reference_dir().join("model"), &dev).expect("load");
    let inputs = reference_inputs(&r);
    assert_eq!(logits(&model, &inputs), logits(&reference, &inputs));
}

#[test]
fn missing_and_misshaped_tensors_are_named() {
    let dev = cpu_device();
    let config = Qwen3VlConfig::preset("tiny").expect("tiny");
    let mut orig = read_safetensors(&reference_dir().join("model/model.safetensors")).expect("orig");
    orig.remove("model.language_model.layers.1.self_attn.k_norm.weight");
    let e =
        Qwen3Vl::from_weights(config.clone(), &WeightMap::from_stored(orig.clone()).expect("map"), &dev).unwrap_err();
    assert_eq!(
        e.to_string(),
        "tensor `model.language_model.layers.1.self_attn.k_norm.weight` is missing from the checkpoint"
    );
    orig.insert(
        "model.language_model.layers.1.self_attn.k_norm.weight".into(),
        HostTensor::new(vec![16], vec![1.0; 16]),
    );
    let e =
        Qwen3Vl::from_weights(config.clone(), &WeightMap::from_stored(orig.clone()).expect("map"), &dev).unwrap_err();
    assert_eq!(
        e.to_string(),
        "tensor `model.language_model.layers.1.self_attn.k_norm.weight`: expected shape [32], found [16]"
    );
    let mut untied = config;
    untied.tie_word_embeddings = false;
    let e = Qwen3Vl::from_weights(untied, &WeightMap::from_stored(orig).expect("map"), &dev).unwrap_err();
    assert!(e.to_string().contains("lm_head.weight"), "{e}");
}

#[test]
fn bf16_checkpoints_load_as_the_rounded_f32_model() {
    let r = reference();
    let dev = cpu_device();
    let model = Qwen3Vl::load_dir(&reference_dir().join("model"), &dev).expect("load");
    let dir = tempfile::tempdir().expect("tmp");
    save_dir(&model, dir.path(), StoreDtype::Bf16).expect("save bf16");
    let text = std::fs::read_to_string(dir.path().join("config.json")).expect("config");
    assert!(text.contains("\"bfloat16\""));
    let bf = Qwen3Vl::load_dir(dir.path(), &dev).expect("load bf16");
    // The same weights rounded in memory give bit-identical logits.
    let orig = read_safetensors(&reference_dir().join("model/model.safetensors")).expect("orig");
    let rounded: BTreeMap<String, HostTensor> = orig
        .into_iter()
        .map(|(k, t)| (k, HostTensor::new(t.shape, t.data.iter().map(|&x| round_bf16(x)).collect())))
        .collect();
    let manual = Qwen3Vl::from_weights(model.config.clone(), &WeightMap::from_stored(rounded).expect("map"), &dev)
        .expect("rounded");
    let inputs = reference_inputs(&r);
    let lb = logits(&bf, &inputs);
    assert_eq!(lb, logits(&manual, &inputs));
    // And bf16 weights stay near the f32 model (relative, loose: weights carry 8 bits).
    let err = max_abs_diff("bf16 logits", &lb, &r["logits"]);
    assert!(err < 0.05 * max_abs(&r["logits"]), "bf16 logits off by {err}");
    assert!(err > 0.0);
}

/// A config the reference does not cover: 6 q / 2 kv heads (groups of 3), head_dim 16, 4 text layers, vision
/// depth 4 with 3 heads and taps [3, 1, 2] (order k picks text layer k), untied head.
fn other_config() -> Qwen3VlConfig {
    let mut c = Qwen3VlConfig::preset("tiny").expect("tiny");
    c.text.num_attention_heads = 6;
    c.text.num_key_value_heads = 2;
    c.text.head_dim = 16;
    c.text.num_hidden_layers = 4;
    c.text.mrope_section = [3, 3, 2];
    c.vision.hidden_size = 48;
    c.vision.num_heads = 3;
    c.vision.deepstack_visual_indexes = vec![3, 1, 2];
    c.tie_word_embeddings = false;
    c
}

/// Two images (grids 1×4×6 and 1×6×4, 6 tokens each) and text between and after them.
fn two_image_inputs(c: &Qwen3VlConfig, seed: u64) -> ModelInputs {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let grids = vec![[1, 4, 6], [1, 6, 4]];
    let n: usize = grids.iter().map(|g| g[1] * g[2]).sum();
    let dim = c.vision.patch_dim();
    let data: Vec<f32> = (0..n * dim).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
    let (vs, ve, img) = (c.vision_start_token_id, c.vision_end_token_id, c.image_token_id);
    let mut ids = vec![244, 11, vs];
    ids.extend(std::iter::repeat_n(img, 6));
    ids.extend([ve, 20, 21, vs]);
    ids.extend(std::iter::repeat_n(img, 6));
    ids.extend([ve, 30, 31, 32, 245, 10]);
    ModelInputs {
        input_ids: vec![ids],
        pixel_values: Some(HostTensor::new(vec![n, dim], data)),
        image_grid_thw: grids,
        ..Default::default()
    }
}

#[test]
fn other_shapes_round_trip_and_run_correctly() {
    let dev = cpu_device();
    let c = other_config();
    let dir = tempfile::tempdir().expect("tmp");
    write_random_checkpoint(&c, 5, dir.path(), StoreDtype::F32).expect("write");
    let model = Qwen3Vl::load_dir(dir.path(), &dev).expect("load");
    assert_eq!(model.config, c);
    let inputs = two_image_inputs(&c, 1);
    let mut trace = Trace::new();
    let out = model.forward(&inputs, None, Some(&mut trace)).expect("forward");
    assert_eq!(out.logits.dims(), [1, 25, 256]);
    // Positions: image 1 (2×3 merged) at cur 3, vision_end at 6, image 2 (3×2) at cur 10, text continues at 13.
    assert_eq!(out.positions.ids[1][0][3..9], [3, 3, 3, 4, 4, 4]);
    assert_eq!(out.positions.ids[2][0][3..9], [3, 4, 5, 3, 4, 5]);
    assert_eq!(out.positions.ids[0][0][9], 6);
    assert_eq!(out.positions.ids[1][0][13..19], [10, 10, 11, 11, 12, 12]);
    assert_eq!(out.positions.ids[0][0][19], 13);
    assert_eq!(out.positions.rope_deltas, vec![13 + 6 - 25]);

    // Save -> load -> identical outputs.
    let dir2 = tempfile::tempdir().expect("tmp");
    save_dir(&model, dir2.path(), StoreDtype::F32).expect("save");
    let back = Qwen3Vl::load_dir(dir2.path(), &dev).expect("reload");
    assert_eq!(logits(&back, &inputs), HostTensor::from_tensor(out.logits.clone()));

    // Untied head: logits = final_norm @ lm_head.T, not the embedding.
    let w = random_weights(&c, 5);
    let head = w.get("lm_head.weight", &[256, 64]).expect("head");
    let h = trace.get("text.final_norm").expect("norm");
    let lg = trace.get("logits").expect("logits");
    let row = 24;
    for v in [0usize, 17, 255] {
        let dot: f32 = (0..64).map(|k| h.data[row * 64 + k] * head.data[v * 64 + k]).sum();
        assert!((dot - lg.data[row * 256 + v]).abs() < 1e-3, "head {v}: {dot} vs {}", lg.data[row * 256 + v]);
    }

    // DeepStack: tap k (from vision block indexes[k]) is added after text layer k, at the image rows only.
    let img_rows: Vec<usize> = (3..9).chain(13..19).collect();
    for k in 0..3 {
        let out_k = trace.get(&format!("text.layer.{k}.out")).expect("out");
        let in_next = trace.get(&format!("text.layer.{}.in", k + 1)).expect("in");
        let ds = trace.get(&format!("vision.deepstack.{k}")).expect("deepstack");
        for pos in 0..25 {
            for j in 0..64 {
                let delta = in_next.data[pos * 64 + j] - out_k.data[pos * 64 + j];
                let want = img_rows.iter().position(|&p| p == pos).map_or(0.0, |i| ds.data[i * 64 + j]);
                assert!((delta - want).abs() < 1e-5, "layer {k} pos {pos}");
            }
        }
    }

    // Cached greedy decoding equals recomputation on this shape too.
    let g = generate(&model, &inputs, &GenerateConfig::greedy(5), None).expect("generate");
    let full =
        generate_recompute(&model, &inputs, &mut Sampler::new(Sampling::Greedy, 0), &GenerateConfig::greedy(5), None)
            .expect("recompute");
    assert_eq!(g.tokens[0], full);
}

#[test]
fn images_attend_only_to_themselves() {
    // Block-diagonal vision attention: image 2's embeddings are the same alone or after image 1.
    let dev = cpu_device();
    let c = other_config();
    let w = random_weights(&c, 9);
    let model = Qwen3Vl::from_weights(c.clone(), &w, &dev).expect("model");
    let inputs = two_image_inputs(&c, 2);
    let pv = inputs.pixel_values.clone().expect("pixels");
    let dim = pv.shape[1];
    let both = drivestack_model::layers::tensor_from(pv.data.clone(), [48, dim], &dev);
    let second = drivestack_model::layers::tensor_from(pv.data[24 * dim..].to_vec(), [24, dim], &dev);
    let a = model.visual.forward(both, &inputs.image_grid_thw, None).expect("both");
    let b = model.visual.forward(second, &inputs.image_grid_thw[1..], None).expect("second");
    let a2 = HostTensor::from_tensor(a.embeds.narrow(0, 6, 6));
    let b2 = HostTensor::from_tensor(b.embeds);
    assert!(max_abs_diff("image 2", &a2, &b2) < 1e-5);
    for k in 0..3 {
        let x = HostTensor::from_tensor(a.deepstack[k].clone().narrow(0, 6, 6));
        let y = HostTensor::from_tensor(b.deepstack[k].clone());
        assert!(max_abs_diff("deepstack", &x, &y) < 1e-5);
    }
}

#[test]
fn gqa_equals_mha_with_repeated_kv_heads() {
    // kv head j serves q heads j*g .. j*g+g-1: an MHA model whose k/v projections repeat each kv head g times
    // (repeat_interleave) must compute the same function.
    let dev = cpu_device();
    let c = other_config();
    let w = random_weights(&c, 3);
    let gqa = Qwen3Vl::from_weights(c.clone(), &w, &dev).expect("gqa");
    let mut cm = c.clone();
    cm.text.num_key_value_heads = 6;
    let mut tensors: BTreeMap<String, HostTensor> = w.iter().map(|(k, t)| (k.to_string(), t.clone())).collect();
    let (hd, d) = (16, 64);
    for i in 0..4 {
        for proj in ["k_proj", "v_proj"] {
            let name = format!("model.language_model.layers.{i}.self_attn.{proj}.weight");
            let t = &tensors[&name];
            let mut data = Vec::new();
            for j in 0..2 {
                for _ in 0..3 {
                    data.extend_from_slice(&t.data[j * hd * d..(j + 1) * hd * d]);
                }
            }
            tensors.insert(name, HostTensor::new(vec![6 * hd, d], data));
        }
    }
    let dir = tempfile::tempdir().expect("tmp");
    save_tensors(&cm, &tensors, dir.path(), StoreDtype::F32).expect("save");
    let mha = Qwen3Vl::load_dir(dir.path(), &dev).expect("mha");
    let inputs = two_image_inputs(&c, 4);
    let err = max_abs_diff("gqa vs mha", &logits(&gqa, &inputs), &logits(&mha, &inputs));
    assert!(err < 1e-4, "{err}");
}

#[test]
fn training_weights_follow_the_transformer_initialisation() {
    use drivestack_model::checkpoint::{expected_tensors, training_weights, Init};
    let c = Qwen3VlConfig::preset("small").expect("small");
    let w = training_weights(&c, 3);
    let specs = expected_tensors(&c);
    assert_eq!(w.iter().count(), specs.len(), "every tensor of the configuration is there");
    let std = |t: &HostTensor| (t.data.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / t.data.len() as f64).sqrt();
    let (layers, depth) = (c.text.num_hidden_layers as f64, c.vision.depth as f64);
    let mut residual = 0;
    for (name, shape, init) in &specs {
        let t = w.get(name, shape).expect("tensor");
        match init {
            Init::NormWeight => assert!(t.data.iter().all(|&x| x == 1.0), "{name}: norm weights are 1"),
            Init::Bias => assert!(t.data.iter().all(|&x| x == 0.0), "{name}: biases are 0"),
            Init::Linear(_) | Init::Normal(_) => {
                let text_out = name.ends_with("o_proj.weight") || name.ends_with("down_proj.weight");
                let vision_out = name.starts_with("model.visual.blocks.")
                    && (name.ends_with("attn.proj.weight") || name.ends_with("mlp.linear_fc2.weight"));
                residual += usize::from(text_out || vision_out);
                let want = if text_out {
                    0.02 / (2.0 * layers).sqrt()
                } else if vision_out {
                    0.02 / (2.0 * depth).sqrt()
                } else {
                    0.02
                };
                let s = std(t);
                assert!((s - want).abs() < 0.1 * want, "{name}: std {s}, expected {want}");
            }
        }
    }
    assert_eq!(residual, 2 * (c.text.num_hidden_layers + c.vision.depth), "two residual projections per block");
    // Seeded: the same seed gives the same bytes, another seed other values.
    let embed = "model.language_model.embed_tokens.weight";
    let shape = [c.text.vocab_size, c.text.hidden_size];
    let get = |m: &WeightMap| m.get(embed, &shape).expect("embedding").data.clone();
    assert_eq!(get(&w), get(&training_weights(&c, 3)));
    assert_ne!(get(&w), get(&training_weights(&c, 4)));
}
