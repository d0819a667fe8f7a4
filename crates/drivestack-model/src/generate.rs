//! Generation with the KV cache: greedy and seeded sampling (temperature, top-k, top-p, in Hugging Face's order),
//! a logits-processor hook (where a grammar mask plugs in), and several continuations of one prefill that share
//! its keys and values instead of recomputing the prefix.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{ModelError, Result};
use crate::model::{ModelInputs, Qwen3Vl};
use crate::text::KvCache;

/// How the next token is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sampling {
    /// Arg-max (the first index on ties, as `torch.argmax`).
    Greedy,
    /// Seeded sampling from `softmax(logits / temperature)` restricted by top-k, then top-p.
    Sample {
        /// Temperature (> 0).
        temperature: f32,
        /// Keep the k most likely tokens (ties with the k-th kept); 0 disables.
        top_k: usize,
        /// Keep the smallest most-likely set with probability ≥ top_p; 1.0 disables.
        top_p: f32,
        /// Seed of the ChaCha8 stream.
        seed: u64,
    },
}

/// Generation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateConfig {
    /// New tokens at most.
    pub max_new_tokens: usize,
    /// Token choice.
    pub sampling: Sampling,
    /// Stop a row after it emits one of these (the stop token is kept).
    pub eos_token_ids: Vec<u32>,
}

impl GenerateConfig {
    /// Greedy decoding of `n` tokens without a stop token.
    pub fn greedy(n: usize) -> Self {
        GenerateConfig { max_new_tokens: n, sampling: Sampling::Greedy, eos_token_ids: Vec::new() }
    }
}

/// Edits the next-token logits of one row before the choice (e.g. sets forbidden tokens to `-inf`).
pub trait LogitsProcessor {
    /// `row`: the continuation index; `generated`: the tokens that row produced so far; `logits`: `[V]`.
    fn process(&mut self, row: usize, generated: &[u32], logits: &mut [f32]);
}

impl<F: FnMut(usize, &[u32], &mut [f32])> LogitsProcessor for F {
    fn process(&mut self, row: usize, generated: &[u32], logits: &mut [f32]) {
        self(row, generated, logits)
    }
}

/// Chooses tokens from logits; one per continuation, each with its own random stream.
#[derive(Debug, Clone)]
pub struct Sampler {
    sampling: Sampling,
    rng: ChaCha8Rng,
}

impl Sampler {
    /// A sampler; the stream is `ChaCha8Rng::seed_from_u64(seed)` with stream id `row`, so rows differ.
    pub fn new(sampling: Sampling, row: u64) -> Self {
        let seed = match sampling {
            Sampling::Sample { seed, .. } => seed,
            Sampling::Greedy => 0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(row);
        Sampler { sampling, rng }
    }

    /// The next token for `logits` `[V]`.
    pub fn pick(&mut self, logits: &[f32]) -> u32 {
        match self.sampling {
            Sampling::Greedy => argmax(logits),
            Sampling::Sample { temperature, top_k, top_p, .. } => {
                let t = if temperature > 0.0 { temperature } else { 1.0 };
                let scaled: Vec<f32> = logits.iter().map(|&x| x / t).collect();
                let mut order: Vec<usize> = (0..scaled.len()).filter(|&i| scaled[i].is_finite()).collect();
                if order.is_empty() {
                    return argmax(logits);
                }
                order.sort_by(|&a, &b| scaled[b].total_cmp(&scaled[a]).then(a.cmp(&b)));
                if top_k > 0 && top_k < order.len() {
                    let kth = scaled[order[top_k - 1]];
                    order.retain(|&i| scaled[i] >= kth);
                }
                let mx = scaled[order[0]] as f64;
                let mut probs: Vec<f64> = order.iter().map(|&i| (scaled[i] as f64 - mx).exp()).collect();
                let z: f64 = probs.iter().sum();
                probs.iter_mut().for_each(|p| *p /= z);
                if top_p < 1.0 {
                    let mut above = 0.0;
                    let mut keep = 0;
                    for p in &probs {
                        if keep > 0 && above >= top_p as f64 {
                            break;
                        }
                        above += p;
                        keep += 1;
                    }
                    order.truncate(keep);
                    probs.truncate(keep);
                    let z: f64 = probs.iter().sum();
                    probs.iter_mut().for_each(|p| *p /= z);
                }
                let u: f64 = self.rng.random::<f64>();
                let mut acc = 0.0;
                for (k, p) in probs.iter().enumerate() {
                    acc += p;
                    if u < acc {
                        return order[k] as u32;
                    }
                }
                order[order.len() - 1] as u32
            }
        }
    }
}

/// Index of the largest value (first on ties; NaN never wins).
pub fn argmax(x: &[f32]) -> u32 {
    let mut best = 0usize;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] || x[best].is_nan() {
            best = i;
        }
    }
    best as u32
}

/// A prefilled prompt: its cache and the logits of its last position. Continue it any number of times.
#[derive(Debug, Clone)]
pub struct Prefix {
    /// The cache after the prompt (one row).
    pub cache: KvCache,
    /// Logits at the last prompt position, `[V]`.
    pub last_logits: Vec<f32>,
}

/// What a generation produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    /// New tokens per continuation (stop token included, nothing after it).
    pub tokens: Vec<Vec<u32>>,
    /// Per continuation, the (processed) logits that chose each token, `[steps][V]`.
    pub logits: Vec<Vec<Vec<f32>>>,
}

/// Runs the prompt once (one row) and keeps its cache.
pub fn prefill(model: &Qwen3Vl, inputs: &ModelInputs) -> Result<Prefix> {
    if inputs.input_ids.len() != 1 {
        return Err(ModelError::Input("prefill takes one prompt".into()));
    }
    let mut cache = KvCache::new(model.config.text.num_hidden_layers);
    let out = model.forward(inputs, Some(&mut cache), None)?;
    let [_, l, v] = out.logits.dims();
    let last = out.logits.narrow(1, l - 1, 1).reshape([v]);
    let last_logits =
        last.try_into_vec_as::<f32>().map_err(|e| ModelError::Input(format!("logits readback: {e:?}")))?;
    Ok(Prefix { cache, last_logits })
}

/// Decodes `samplers.len()` continuations of `prefix` together (one batch, the prefix's keys and values shared,
/// not recomputed). Row r uses `samplers[r]`; `processor` sees every row's logits before the choice.
pub fn continue_prefix(
    model: &Qwen3Vl,
    prefix: &Prefix,
    samplers: &mut [Sampler],
    config: &GenerateConfig,
    mut processor: Option<&mut dyn LogitsProcessor>,
) -> Result<Generation> {
    let n = samplers.len();
    let mut gen = Generation { tokens: vec![Vec::new(); n], logits: vec![Vec::new(); n] };
    if n == 0 || config.max_new_tokens == 0 {
        return Ok(gen);
    }
    let v = prefix.last_logits.len();
    let mut cache = prefix.cache.fork(0, n);
    let mut step_logits: Vec<Vec<f32>> = vec![prefix.last_logits.clone(); n];
    let mut done = vec![false; n];
    for step in 0..config.max_new_tokens {
        let mut next = vec![0u32; n];
        for r in 0..n {
            if done[r] {
                continue;
            }
            let logits = &mut step_logits[r];
            if let Some(p) = processor.as_deref_mut() {
                p.process(r, &gen.tokens[r], logits);
            }
            let tok = samplers[r].pick(logits);
            gen.logits[r].push(logits.clone());
            gen.tokens[r].push(tok);
            next[r] = tok;
            if config.eos_token_ids.contains(&tok) {
                done[r] = true;
            }
        }
        if step + 1 == config.max_new_tokens || done.iter().all(|&d| d) {
            break;
        }
        let logits = model.decode(&next, &mut cache)?;
        let flat = logits.try_into_vec_as::<f32>().map_err(|e| ModelError::Input(format!("logits readback: {e:?}")))?;
        for (r, row) in step_logits.iter_mut().enumerate() {
            row.copy_from_slice(&flat[r * v..(r + 1) * v]);
        }
    }
    Ok(gen)
}

/// Prefill then one continuation: the usual `generate`.
pub fn generate(
    model: &Qwen3Vl,
    inputs: &ModelInputs,
    config: &GenerateConfig,
    processor: Option<&mut dyn LogitsProcessor>,
) -> Result<Generation> {
    let prefix = prefill(model, inputs)?;
    let mut samplers = [Sampler::new(config.sampling, 0)];
    continue_prefix(model, &prefix, &mut samplers, config, processor)
}

/// Generation without a cache: every step re-runs the whole sequence (the check for the cached path).
pub fn generate_recompute(
    model: &Qwen3Vl,
    inputs: &ModelInputs,
    sampler: &mut Sampler,
    config: &GenerateConfig,
    mut processor: Option<&mut dyn LogitsProcessor>,
) -> Result<Vec<u32>> {
    let mut cur = inputs.clone();
    let mut out = Vec::new();
    for _ in 0..config.max_new_tokens {
        let f = model.forward(&cur, None, None)?;
        let [_, l, v] = f.logits.dims();
        let mut logits = f
            .logits
            .narrow(1, l - 1, 1)
            .reshape([v])
            .try_into_vec_as::<f32>()
            .map_err(|e| ModelError::Input(format!("logits readback: {e:?}")))?;
        if let Some(p) = processor.as_deref_mut() {
            p.process(0, &out, &mut logits);
        }
        let tok = sampler.pick(&logits);
        out.push(tok);
        if config.eos_token_ids.contains(&tok) {
            break;
        }
        cur.input_ids[0].push(tok);
        if let Some(t) = cur.mm_token_type_ids.as_mut() {
            t[0].push(0);
        }
        if let Some(m) = cur.attention_mask.as_mut() {
            m[0].push(1);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_takes_the_first_maximum() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, -1.0]), 1);
        assert_eq!(argmax(&[f32::NAN, 0.5, 0.2]), 1);
    }

    #[test]
    fn top_k_and_top_p_restrict_the_support() {
        let logits = [2.0f32, 1.0, 0.5, 0.0, -1.0];
        let mut counts = [0usize; 5];
        let mut s = Sampler::new(Sampling::Sample { temperature: 1.0, top_k: 2, top_p: 1.0, seed: 7 }, 0);
        for _ in 0..2000 {
            counts[s.pick(&logits) as usize] += 1;
        }
        assert_eq!(counts[2] + counts[3] + counts[4], 0);
        // p(0)/p(1) = e under top-k 2: 0.731.
        let f = counts[0] as f64 / 2000.0;
        assert!((f - 0.731).abs() < 0.04, "{f}");
        // softmax = [.56, .21, .13, .08, .03]: top_p 0.7 keeps {0, 1} (0.56 < 0.7 before adding token 1).
        let mut s = Sampler::new(Sampling::Sample { temperature: 1.0, top_k: 0, top_p: 0.7, seed: 7 }, 0);
        let mut seen = [false; 5];
        for _ in 0..2000 {
            seen[s.pick(&logits) as usize] = true;
        }
        assert_eq!(seen, [true, true, false, false, false]);
    }

    #[test]
    fn sampling_is_seeded() {
        let logits: Vec<f32> = (0..50).map(|i| (i as f32 * 0.37).sin()).collect();
        let draw = |seed, row| {
            let mut s = Sampler::new(Sampling::Sample { temperature: 0.8, top_k: 20, top_p: 0.95, seed }, row);
            (0..64).map(|_| s.pick(&logits)).collect::<Vec<_>>()
        };
        assert_eq!(draw(3, 0), draw(3, 0));
        assert_ne!(draw(3, 0), draw(4, 0));
        assert_ne!(draw(3, 0), draw(3, 1));
    }
}
