//! Checkpoints in the Hugging Face layout: the tensor names and shapes a configuration implies, saving a model
//! (`config.json` + `model.safetensors`, f32 or bf16), and seeded random checkpoints of any shape (tests, the
//! `small` bench preset).

use std::collections::BTreeMap;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::Qwen3VlConfig;
use crate::error::{ModelError, Result};
use crate::model::Qwen3Vl;
use crate::weights::{write_atomic, write_safetensors, HostTensor, StoreDtype, WeightMap};

/// How a tensor is initialised by [`random_weights`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// `1 + U(-0.1, 0.1)` (norm weights).
    NormWeight,
    /// `N(0, 0.1²)` (biases).
    Bias,
    /// `N(0, 1/fan_in)` (linear / conv weights).
    Linear(usize),
    /// `N(0, std²)` (embeddings, position tables).
    Normal(f32),
}

/// Every tensor of a checkpoint with this configuration: canonical name, shape and init.
pub fn expected_tensors(c: &Qwen3VlConfig) -> Vec<(String, Vec<usize>, Init)> {
    let mut out = Vec::new();
    let mut push = |n: String, s: Vec<usize>, i: Init| out.push((n, s, i));
    let v = &c.vision;
    let dv = v.hidden_size;
    let k = v.patch_dim();
    push(
        "model.visual.patch_embed.proj.weight".into(),
        vec![dv, v.in_channels, v.temporal_patch_size, v.patch_size, v.patch_size],
        Init::Linear(k),
    );
    push("model.visual.patch_embed.proj.bias".into(), vec![dv], Init::Bias);
    push("model.visual.pos_embed.weight".into(), vec![v.num_position_embeddings, dv], Init::Normal(0.5));
    let lin = |push: &mut dyn FnMut(String, Vec<usize>, Init), p: String, inp: usize, o: usize, bias: bool| {
        push(format!("{p}.weight"), vec![o, inp], Init::Linear(inp));
        if bias {
            push(format!("{p}.bias"), vec![o], Init::Bias);
        }
    };
    let ln = |push: &mut dyn FnMut(String, Vec<usize>, Init), p: String, d: usize| {
        push(format!("{p}.weight"), vec![d], Init::NormWeight);
        push(format!("{p}.bias"), vec![d], Init::Bias);
    };
    for i in 0..v.depth {
        let p = format!("model.visual.blocks.{i}");
        ln(&mut push, format!("{p}.norm1"), dv);
        ln(&mut push, format!("{p}.norm2"), dv);
        lin(&mut push, format!("{p}.attn.qkv"), dv, 3 * dv, true);
        lin(&mut push, format!("{p}.attn.proj"), dv, dv, true);
        lin(&mut push, format!("{p}.mlp.linear_fc1"), dv, v.intermediate_size, true);
        lin(&mut push, format!("{p}.mlp.linear_fc2"), v.intermediate_size, dv, true);
    }
    let unit = v.spatial_merge_size * v.spatial_merge_size;
    ln(&mut push, "model.visual.merger.norm".into(), dv);
    lin(&mut push, "model.visual.merger.linear_fc1".into(), dv * unit, dv * unit, true);
    lin(&mut push, "model.visual.merger.linear_fc2".into(), dv * unit, v.out_hidden_size, true);
    for kk in 0..v.deepstack_visual_indexes.len() {
        let p = format!("model.visual.deepstack_merger_list.{kk}");
        ln(&mut push, format!("{p}.norm"), dv * unit);
        lin(&mut push, format!("{p}.linear_fc1"), dv * unit, dv * unit, true);
        lin(&mut push, format!("{p}.linear_fc2"), dv * unit, v.out_hidden_size, true);
    }
    let t = &c.text;
    let (d, hd, hq, hkv) = (t.hidden_size, t.head_dim, t.num_attention_heads, t.num_key_value_heads);
    push("model.language_model.embed_tokens.weight".into(), vec![t.vocab_size, d], Init::Normal(1.0));
    let rms = |push: &mut dyn FnMut(String, Vec<usize>, Init), p: String, d: usize| {
        push(format!("{p}.weight"), vec![d], Init::NormWeight);
    };
    for i in 0..t.num_hidden_layers {
        let p = format!("model.language_model.layers.{i}");
        rms(&mut push, format!("{p}.input_layernorm"), d);
        lin(&mut push, format!("{p}.self_attn.q_proj"), d, hq * hd, t.attention_bias);
        lin(&mut push, format!("{p}.self_attn.k_proj"), d, hkv * hd, t.attention_bias);
        lin(&mut push, format!("{p}.self_attn.v_proj"), d, hkv * hd, t.attention_bias);
        lin(&mut push, format!("{p}.self_attn.o_proj"), hq * hd, d, t.attention_bias);
        rms(&mut push, format!("{p}.self_attn.q_norm"), hd);
        rms(&mut push, format!("{p}.self_attn.k_norm"), hd);
        rms(&mut push, format!("{p}.post_attention_layernorm"), d);
        lin(&mut push, format!("{p}.mlp.gate_proj"), d, t.intermediate_size, false);
        lin(&mut push, format!("{p}.mlp.up_proj"), d, t.intermediate_size, false);
        lin(&mut push, format!("{p}.mlp.down_proj"), t.intermediate_size, d, false);
    }
    rms(&mut push, "model.language_model.norm".into(), d);
    if !c.tie_word_embeddings {
        push("lm_head.weight".into(), vec![t.vocab_size, d], Init::Linear(d));
    }
    out
}

/// One standard normal draw (Box-Muller, two uniforms from `rng`); shared with the actor's seeded initialiser.
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller; u1 in (0, 1].
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// Every tensor of `c`, drawn in name order from one ChaCha8 stream seeded with `seed`: element by element,
/// `draw(name, init, rng)`. The same seed gives the same bytes.
fn seeded_weights(c: &Qwen3VlConfig, seed: u64, mut draw: impl FnMut(&str, Init, &mut ChaCha8Rng) -> f32) -> WeightMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut specs = expected_tensors(c);
    specs.sort_by(|a, b| a.0.cmp(&b.0));
    let mut w = WeightMap::default();
    for (name, shape, init) in specs {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|_| draw(&name, init, &mut rng)).collect();
        w.insert(&name, HostTensor::new(shape, data));
    }
    w
}

/// A seeded random checkpoint at O(1) scale (every component visibly changes the output), tensors drawn in
/// name order from one ChaCha8 stream: the same seed gives the same bytes.
pub fn random_weights(c: &Qwen3VlConfig, seed: u64) -> WeightMap {
    seeded_weights(c, seed, |_, init, rng| match init {
        Init::NormWeight => 1.0 + (rng.random::<f32>() * 0.2 - 0.1),
        Init::Bias => 0.1 * normal(rng),
        Init::Linear(fan_in) => normal(rng) / (fan_in as f32).sqrt(),
        Init::Normal(std) => std * normal(rng),
    })
}

/// A seeded checkpoint for training from scratch, in the usual transformer initialisation (GPT-2's): every
/// weight matrix and embedding `N(0, 0.02²)`, the projections that write into a residual stream (attention
/// output, MLP down projection of both the decoder and the vision tower) further scaled by `1/√(2·layers)`,
/// biases 0, norm weights 1. Unlike [`random_weights`] (O(1) everywhere, so that every component is visible in
/// a parity test), each block starts close to the identity and the token embedding is not swamped by the blocks'
/// outputs. Drawn in name order from one ChaCha8 stream.
pub fn training_weights(c: &Qwen3VlConfig, seed: u64) -> WeightMap {
    const STD: f32 = 0.02;
    let text_residual = STD / (2.0 * c.text.num_hidden_layers.max(1) as f32).sqrt();
    let vision_residual = STD / (2.0 * c.vision.depth.max(1) as f32).sqrt();
    seeded_weights(c, seed, |name, init, rng| match init {
        Init::NormWeight => 1.0,
        Init::Bias => 0.0,
        Init::Linear(_) | Init::Normal(_) => {
            let std = if name.ends_with("o_proj.weight") || name.ends_with("down_proj.weight") {
                text_residual
            } else if name.starts_with("model.visual.blocks.")
                && (name.ends_with("attn.proj.weight") || name.ends_with("mlp.linear_fc2.weight"))
            {
                vision_residual
            } else {
                STD
            };
            std * normal(rng)
        }
    })
}

/// Writes `config.json` (v5 dialect) and `model.safetensors` into `dir` (created if needed).
pub fn save_dir(model: &Qwen3Vl, dir: &Path, dtype: StoreDtype) -> Result<()> {
    let tensors: BTreeMap<String, HostTensor> = model.export().into_iter().collect();
    save_tensors(&model.config, &tensors, dir, dtype)
}

/// Writes a configuration and tensors (canonical names) as a checkpoint directory.
pub fn save_tensors(
    c: &Qwen3VlConfig,
    tensors: &BTreeMap<String, HostTensor>,
    dir: &Path,
    dtype: StoreDtype,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
    let mut json = c.to_json();
    json["dtype"] = serde_json::json!(match dtype {
        StoreDtype::F32 => "float32",
        StoreDtype::Bf16 => "bfloat16",
    });
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| ModelError::Config { path: dir.join("config.json"), message: e.to_string() })?;
    write_atomic(&dir.join("config.json"), text.as_bytes())?;
    write_safetensors(&dir.join("model.safetensors"), tensors, dtype)
}

/// Writes a seeded random checkpoint of `c` into `dir`.
pub fn write_random_checkpoint(c: &Qwen3VlConfig, seed: u64, dir: &Path, dtype: StoreDtype) -> Result<()> {
    let w = random_weights(c, seed);
    let mut tensors = BTreeMap::new();
    for (name, t) in w.iter() {
        tensors.insert(name.to_string(), t.clone());
    }
    save_tensors(c, &tensors, dir, dtype)
}
