//! What `drivestack inspect hf` and `drivestack bench model` run: the model on stored inputs with the reference's
//! output names, a greedy continuation for a person, and prefill / decode timings.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use crate::checkpoint::random_weights;
use crate::config::Qwen3VlConfig;
use crate::error::{ModelError, Result};
use crate::generate::{continue_prefix, generate, prefill, GenerateConfig, Sampler, Sampling};
use crate::model::{ModelInputs, Qwen3Vl};
use crate::preprocess::{preprocess, ImageProcessorConfig, RgbImage};
use crate::tokenizer::{chat_prompt, TextTokenizer};
use crate::trace::Trace;
use crate::weights::{read_i64, read_safetensors, write_mixed_safetensors, HostTensor};

fn rows(name: &str, shape: &[usize], vals: &[i64]) -> Result<Vec<Vec<i64>>> {
    match shape {
        [b, l] => Ok((0..*b).map(|i| vals[i * l..(i + 1) * l].to_vec()).collect()),
        [l] => Ok(vec![vals[..*l].to_vec()]),
        _ => Err(ModelError::Input(format!("{name} has shape {shape:?}, expected [B, L]"))),
    }
}

/// Reads `input_ids`, `pixel_values`, `image_grid_thw` and (when present) `attention_mask`, `mm_token_type_ids`.
pub fn read_inputs(path: &Path) -> Result<ModelInputs> {
    let (shape, ids) =
        read_i64(path, "input_ids")?.ok_or_else(|| ModelError::Input(format!("{}: no `input_ids`", path.display())))?;
    let input_ids = rows("input_ids", &shape, &ids)?
        .into_iter()
        .map(|r| {
            r.into_iter().map(|x| u32::try_from(x).map_err(|_| ModelError::Input(format!("token id {x}")))).collect()
        })
        .collect::<Result<Vec<Vec<u32>>>>()?;
    let attention_mask = read_i64(path, "attention_mask")?.map(|(s, v)| rows("attention_mask", &s, &v)).transpose()?;
    let mm_token_type_ids = read_i64(path, "mm_token_type_ids")?
        .map(|(s, v)| rows("mm_token_type_ids", &s, &v))
        .transpose()?
        .map(|r| r.into_iter().map(|row| row.into_iter().map(|x| x as u8).collect()).collect());
    let floats = read_safetensors(path)?;
    let pixel_values = floats.get("pixel_values").cloned();
    let image_grid_thw = match read_i64(path, "image_grid_thw")? {
        Some((s, v)) if s.len() == 2 && s[1] == 3 => v
            .chunks_exact(3)
            .map(|g| {
                if g.iter().any(|&x| x <= 0) {
                    Err(ModelError::Input(format!("image_grid_thw row {g:?}")))
                } else {
                    Ok([g[0] as usize, g[1] as usize, g[2] as usize])
                }
            })
            .collect::<Result<Vec<_>>>()?,
        Some((s, _)) => return Err(ModelError::Input(format!("image_grid_thw has shape {s:?}, expected [n, 3]"))),
        None => Vec::new(),
    };
    Ok(ModelInputs { input_ids, attention_mask, mm_token_type_ids, pixel_values, image_grid_thw })
}

/// Runs the model on the inputs file and writes `logits`, `position_ids`, `rope_deltas`, `text.layer.{i}.out` and
/// the greedy `generate.sequences` (prompt + `max_new_tokens`, first row) to `out`. Returns the new tokens.
pub fn inspect_hf(model: &Qwen3Vl, inputs_path: &Path, out: &Path, max_new_tokens: usize) -> Result<Vec<u32>> {
    let inputs = read_inputs(inputs_path)?;
    let mut trace = Trace::new();
    let fwd = model.forward(&inputs, None, Some(&mut trace))?;
    let mut floats: BTreeMap<String, HostTensor> = BTreeMap::new();
    floats.insert("logits".into(), HostTensor::from_tensor(fwd.logits));
    for (k, t) in &trace.tensors {
        if k.starts_with("text.layer.") && k.ends_with(".out") {
            floats.insert(k.clone(), t.clone());
        }
    }
    let (b, l) = (inputs.input_ids.len(), inputs.input_ids[0].len());
    let mut ints = BTreeMap::new();
    let pos: Vec<i64> = fwd.positions.ids.iter().flat_map(|a| a.iter().flatten().copied()).collect();
    ints.insert("position_ids".to_string(), (vec![3, b, l], pos));
    ints.insert("rope_deltas".to_string(), (vec![b, 1], fwd.positions.rope_deltas.clone()));
    let first = ModelInputs {
        input_ids: vec![inputs.input_ids[0].clone()],
        attention_mask: inputs.attention_mask.as_ref().map(|m| vec![m[0].clone()]),
        mm_token_type_ids: inputs.mm_token_type_ids.as_ref().map(|m| vec![m[0].clone()]),
        ..inputs
    };
    let g = generate(model, &first, &GenerateConfig::greedy(max_new_tokens), None)?;
    let seq: Vec<i64> = first.input_ids[0].iter().chain(&g.tokens[0]).map(|&x| x as i64).collect();
    ints.insert("generate.sequences".to_string(), (vec![1, seq.len()], seq));
    write_mixed_safetensors(out, &floats, &ints)?;
    Ok(g.tokens[0].clone())
}

/// Finds `name` in the checkpoint directory or its `processor/` sibling folder.
fn find_file(dir: &Path, name: &str) -> Option<std::path::PathBuf> {
    [dir.join(name), dir.join("processor").join(name), dir.join("..").join("processor").join(name)]
        .into_iter()
        .find(|p| p.exists())
}

/// The greedy continuation of a chat prompt with one image, decoded to text (needs `tokenizer.json`).
pub fn describe_image(
    model: &Qwen3Vl,
    dir: &Path,
    image: &Path,
    prompt: &str,
    max_new_tokens: usize,
) -> Result<String> {
    let tok_path = find_file(dir, "tokenizer.json")
        .ok_or_else(|| ModelError::Tokenizer(format!("no tokenizer.json in {}", dir.display())))?;
    let tokenizer = TextTokenizer::from_file(&tok_path)?;
    let proc = match find_file(dir, "preprocessor_config.json") {
        Some(p) => ImageProcessorConfig::from_file(&p)?,
        None => ImageProcessorConfig::default(),
    };
    let img = preprocess(&RgbImage::open(image)?, &proc)?;
    let ids = tokenizer.encode(&chat_prompt(prompt, img.num_tokens(proc.merge_size)))?;
    let inputs = ModelInputs {
        input_ids: vec![ids],
        pixel_values: Some(img.pixel_values.clone()),
        image_grid_thw: vec![img.grid_thw],
        ..Default::default()
    };
    let eos = model.config.text.eos_token_id.into_iter().collect();
    let g = generate(
        model,
        &inputs,
        &GenerateConfig { eos_token_ids: eos, ..GenerateConfig::greedy(max_new_tokens) },
        None,
    )?;
    tokenizer.decode(&g.tokens[0], true)
}

/// Timings of one bench run.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchTimes {
    /// Median prefill latency (vision + prompt), milliseconds.
    pub prefill_ms: f64,
    /// Median decode throughput, tokens per second (one row, KV cache).
    pub decode_tokens_per_s: f64,
    /// Every measured prefill latency, milliseconds.
    pub prefill_ms_runs: Vec<f64>,
    /// Every measured decode throughput, tokens per second.
    pub decode_runs: Vec<f64>,
    /// Runs the medians are taken over.
    pub runs: usize,
    /// Prompt tokens.
    pub prompt_tokens: usize,
}

/// The bench prompt: one 256×448 image (16×28 patches, 112 tokens) and about 40 text tokens, ids in the vocab.
pub fn bench_inputs(c: &Qwen3VlConfig) -> ModelInputs {
    let grid = [1, 256 / c.vision.patch_size, 448 / c.vision.patch_size];
    let n = grid[1] * grid[2];
    let m = c.vision.spatial_merge_size;
    let dim = c.vision.patch_dim();
    let pixels: Vec<f32> = (0..n * dim).map(|i| ((i * 7919 % 255) as f32 - 127.5) / 127.5).collect();
    let vocab = c.text.vocab_size as u32;
    let text = |k: u32| (k * 37 + 11) % (vocab.saturating_sub(16).max(1));
    let mut ids: Vec<u32> = (0..6).map(text).collect();
    ids.push(c.vision_start_token_id);
    ids.extend(std::iter::repeat_n(c.image_token_id, n / (m * m)));
    ids.push(c.vision_end_token_id);
    ids.extend((6..40).map(text));
    ModelInputs {
        input_ids: vec![ids],
        pixel_values: Some(HostTensor::new(vec![n, dim], pixels)),
        image_grid_thw: vec![grid],
        ..Default::default()
    }
}

/// The `small` preset model: from a checkpoint directory, or seeded random weights.
pub fn bench_model(dir: Option<&Path>, device: &burn::tensor::Device) -> Result<Qwen3Vl> {
    match dir {
        Some(d) => Qwen3Vl::load_dir(d, device),
        None => {
            let c = Qwen3VlConfig::preset("small").expect("the small preset exists");
            Qwen3Vl::from_weights(c.clone(), &random_weights(&c, 0), device)
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Measures prefill latency and decode throughput after one warm-up run: the median of `runs` runs, each
/// decoding `decode_tokens` tokens.
pub fn bench(model: &Qwen3Vl, runs: usize, decode_tokens: usize) -> Result<BenchTimes> {
    let inputs = bench_inputs(&model.config);
    let cfg = GenerateConfig::greedy(decode_tokens + 1);
    let mut pre = Vec::new();
    let mut dec = Vec::new();
    for r in 0..runs.max(1) + 1 {
        let t0 = Instant::now();
        let prefix = prefill(model, &inputs)?;
        let t1 = Instant::now();
        let mut s = [Sampler::new(Sampling::Greedy, 0)];
        continue_prefix(model, &prefix, &mut s, &cfg, None)?;
        let t2 = Instant::now();
        if r > 0 {
            pre.push((t1 - t0).as_secs_f64() * 1e3);
            dec.push(decode_tokens as f64 / (t2 - t1).as_secs_f64());
        }
    }
    Ok(BenchTimes {
        prefill_ms: median(pre.clone()),
        decode_tokens_per_s: median(dec.clone()),
        prefill_ms_runs: pre,
        decode_runs: dec,
        runs: runs.max(1),
        prompt_tokens: inputs.input_ids[0].len(),
    })
}
