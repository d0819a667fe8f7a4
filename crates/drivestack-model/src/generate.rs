//! Generation with the KV cache: greedy and seeded sampling (temperature, top-k, top-p, in Hugging Face's order),
//! a logits-processor hook (where a grammar mask plugs in), several continuations of one prefill that share its
//! keys and values instead of recomputing the prefix, and the log-probability of every chosen token (what GRPO's
//! ratio and KL need). One decoding loop, [`decode_rows`], serves the plain model and the actor.

use std::ops::Range;

use burn::tensor::{Tensor, TensorData};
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
    /// `row`: the continuation index; `generated`: the tokens that row produced so far; `logits`: the logits of
    /// the step's [`LogitsProcessor::window`] (`[V]` without one).
    fn process(&mut self, row: usize, generated: &[u32], logits: &mut [f32]);

    /// The ids that step `step` may choose from, when they are one contiguous range shared by every row: only
    /// that slice of the logits is read back from the device (a 64-id slice of a 150k vocabulary), and
    /// [`LogitsProcessor::process`], the sampler and the log-probability see the slice — the same choice as
    /// masking every other id to `-inf`. `None` (the default): the whole vocabulary.
    fn window(&self, _step: usize) -> Option<Range<u32>> {
        None
    }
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
    /// Per continuation, the (processed) logits that chose each token, `[steps][V]` (the window's slice when the
    /// processor gives one).
    pub logits: Vec<Vec<Vec<f32>>>,
    /// Per continuation, `log p(token)` of each chosen token under the distribution it was drawn from:
    /// `log_softmax(processed logits / temperature)` (temperature 1 for greedy). Top-k / top-p truncation is not
    /// part of it, so a policy-gradient ratio recomputed by teacher forcing matches it only for plain sampling.
    pub logprobs: Vec<Vec<f32>>,
}

/// `log softmax(logits / temperature)[index]`, in f64 (ids at `-inf` take no mass).
pub fn log_prob(logits: &[f32], index: usize, temperature: f32) -> f32 {
    let t = if temperature > 0.0 { temperature as f64 } else { 1.0 };
    let mx = logits.iter().copied().filter(|x| x.is_finite()).fold(f32::NEG_INFINITY, f32::max) as f64;
    if !mx.is_finite() {
        return f32::NEG_INFINITY;
    }
    let z: f64 = logits.iter().filter(|x| x.is_finite()).map(|&x| ((x as f64 - mx) / t).exp()).sum();
    ((logits[index] as f64 - mx) / t - z.ln()) as f32
}

impl Sampling {
    /// The temperature the tokens are drawn at (1 for greedy).
    pub fn temperature(&self) -> f32 {
        match *self {
            Sampling::Greedy => 1.0,
            Sampling::Sample { temperature, .. } => temperature,
        }
    }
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
    processor: Option<&mut dyn LogitsProcessor>,
) -> Result<Generation> {
    let n = samplers.len();
    if n == 0 || config.max_new_tokens == 0 {
        return Ok(Generation {
            tokens: vec![Vec::new(); n],
            logits: vec![Vec::new(); n],
            logprobs: vec![Vec::new(); n],
        });
    }
    let v = prefix.last_logits.len();
    let first: Vec<f32> = (0..n).flat_map(|_| prefix.last_logits.iter().copied()).collect();
    let first = Tensor::<2>::from_data(TensorData::new(first, [n, v]), &model.device());
    let mut cache = prefix.cache.fork(0, n);
    decode_rows(first, |next| model.decode(next, &mut cache), samplers, config, processor)
}

/// The decoding loop every generator shares: `first` `[n, V]` holds the logits that predict each row's first new
/// token, `feed` takes one token per row and returns the next logits `[n, V]` (a decoder step with its cache).
/// Row r chooses with `samplers[r]` after `processor`; a row that emitted a stop token is finished (it is fed
/// token 0 while others go on, and nothing more is recorded for it). The last token is not fed: its logits would
/// only predict what comes after the budget.
pub fn decode_rows(
    first: Tensor<2>,
    mut feed: impl FnMut(&[u32]) -> Result<Tensor<2>>,
    samplers: &mut [Sampler],
    config: &GenerateConfig,
    mut processor: Option<&mut dyn LogitsProcessor>,
) -> Result<Generation> {
    let n = samplers.len();
    let mut gen =
        Generation { tokens: vec![Vec::new(); n], logits: vec![Vec::new(); n], logprobs: vec![Vec::new(); n] };
    if n == 0 || config.max_new_tokens == 0 {
        return Ok(gen);
    }
    let [rows, v] = first.dims();
    if rows != n {
        return Err(ModelError::Input(format!("{rows} rows of logits for {n} samplers")));
    }
    let mut logits = first;
    let mut done = vec![false; n];
    for step in 0..config.max_new_tokens {
        let window = processor.as_deref().and_then(|p| p.window(step)).unwrap_or(0..v as u32);
        if window.start >= window.end || window.end as usize > v {
            return Err(ModelError::Input(format!("step {step} allows ids {window:?} of a {v}-id vocabulary")));
        }
        let width = (window.end - window.start) as usize;
        let slice = if width == v { logits } else { logits.narrow(1, window.start as usize, width) };
        let host = slice.try_into_vec_as::<f32>().map_err(|e| ModelError::Input(format!("logits readback: {e:?}")))?;
        let mut next = vec![0u32; n];
        for r in 0..n {
            if done[r] {
                continue;
            }
            let mut row = host[r * width..(r + 1) * width].to_vec();
            if let Some(p) = processor.as_deref_mut() {
                p.process(r, &gen.tokens[r], &mut row);
            }
            let k = samplers[r].pick(&row) as usize;
            let tok = window.start + k as u32;
            gen.logprobs[r].push(log_prob(&row, k, samplers[r].sampling.temperature()));
            gen.logits[r].push(row);
            gen.tokens[r].push(tok);
            next[r] = tok;
            if config.eos_token_ids.contains(&tok) {
                done[r] = true;
            }
        }
        if step + 1 == config.max_new_tokens || done.iter().all(|&d| d) {
            break;
        }
        logits = feed(&next)?;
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
    fn log_probabilities_follow_the_tempered_softmax() {
        // softmax([0, ln 3]) = [1/4, 3/4]; a masked id takes no mass; temperature 2 halves the logits.
        let l = [0.0f32, 3f32.ln(), f32::NEG_INFINITY];
        assert!((log_prob(&l, 1, 1.0) - 0.75f32.ln()).abs() < 1e-6);
        assert!((log_prob(&l, 0, 1.0) - 0.25f32.ln()).abs() < 1e-6);
        assert_eq!(log_prob(&l, 2, 1.0), f32::NEG_INFINITY);
        let want = (3f64.sqrt() / (1.0 + 3f64.sqrt())).ln() as f32;
        assert!((log_prob(&l, 1, 2.0) - want).abs() < 1e-6);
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
