//! KV-cache generation: the reference's greedy tokens and per-step logits, shared-prefix continuations equal to
//! full recomputation, a multi-token extension equal to token-by-token decoding, the logits-processor hook.

use crate::common::*;
use drivestack_model::generate::{
    continue_prefix, generate, generate_recompute, prefill, GenerateConfig, Sampler, Sampling,
};
use drivestack_model::{cpu_device, HostTensor, Qwen3Vl};

fn load() -> Qwen3Vl {
    Qwen3Vl::load_dir(&reference_dir().join("model"), &cpu_device()).expect("tiny checkpoint loads")
}

#[test]
fn greedy_tokens_and_step_logits_match_the_reference() {
    let r = reference();
    let model = load();
    let inputs = reference_inputs(&r);
    let g = generate(&model, &inputs, &GenerateConfig::greedy(8), None).expect("generate");
    let (_, seq) = reference_ints("generate.sequences");
    let want: Vec<u32> = seq[47..].iter().map(|&x| x as u32).collect();
    assert_eq!(g.tokens[0], want);
    let got = HostTensor::new(vec![1, 8, 256], g.logits[0].iter().flatten().copied().collect());
    let err = assert_close("generate.logits", &got, &r["generate.logits"], 1e-4);
    eprintln!("generate.logits max|err| {err:.3e}");
}

#[test]
fn shared_prefix_continuations_equal_full_recompute() {
    let r = reference();
    let model = load();
    let inputs = reference_inputs(&r);
    let prefix = prefill(&model, &inputs).expect("prefill");
    let sampling = Sampling::Sample { temperature: 1.3, top_k: 50, top_p: 0.95, seed: 11 };
    let cfg = GenerateConfig { max_new_tokens: 6, sampling, eos_token_ids: vec![] };
    let mut samplers: Vec<Sampler> = (0..3).map(|row| Sampler::new(sampling, row)).collect();
    samplers.push(Sampler::new(Sampling::Greedy, 0));
    let g = continue_prefix(&model, &prefix, &mut samplers, &cfg, None).expect("continue");
    let distinct: std::collections::BTreeSet<&Vec<u32>> = g.tokens.iter().collect();
    assert!(distinct.len() >= 2, "the sampled continuations should differ: {:?}", g.tokens);
    for (row, toks) in g.tokens.iter().enumerate() {
        let mut s = if row < 3 { Sampler::new(sampling, row as u64) } else { Sampler::new(Sampling::Greedy, 0) };
        let full = generate_recompute(&model, &inputs, &mut s, &cfg, None).expect("recompute");
        assert_eq!(&full, toks, "row {row}");
    }
    // A second use of the same prefix gives the same tokens (the prefix is not consumed).
    let mut again: Vec<Sampler> = (0..1).map(|row| Sampler::new(sampling, row)).collect();
    let g2 = continue_prefix(&model, &prefix, &mut again, &cfg, None).expect("again");
    assert_eq!(g2.tokens[0], g.tokens[0]);
}

#[test]
fn a_multi_token_extension_equals_token_by_token_decoding() {
    let r = reference();
    let model = load();
    let inputs = reference_inputs(&r);
    let prefix = prefill(&model, &inputs).expect("prefill");
    // Two rows of a forked cache, four new tokens each (different per row).
    let tokens: Vec<Vec<u32>> = vec![vec![5, 17, 200, 3], vec![9, 9, 41, 250]];
    let mut cache = prefix.cache.fork(0, 2);
    let all = model.extend(&tokens, &mut cache).expect("extend");
    assert_eq!(all.dims(), [2, 4, 256]);
    assert_eq!(cache.len, prefix.cache.len + 4);
    let got = all.into_data().try_to_vec::<f32>().expect("f32");
    let mut step = prefix.cache.fork(0, 2);
    for t in 0..4 {
        let one = model.decode(&[tokens[0][t], tokens[1][t]], &mut step).expect("decode");
        let want = one.into_data().try_to_vec::<f32>().expect("f32");
        for row in 0..2 {
            let a = &got[(row * 4 + t) * 256..(row * 4 + t + 1) * 256];
            let b = &want[row * 256..(row + 1) * 256];
            let err = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(err < 1e-4, "row {row}, token {t}: max |err| {err:.3e}");
        }
    }
    // Rows of different lengths are refused.
    let mut c = prefix.cache.fork(0, 2);
    assert!(model.extend(&[vec![1, 2], vec![3]], &mut c).is_err());
}

#[test]
fn the_logits_processor_constrains_the_choice() {
    let r = reference();
    let model = load();
    let inputs = reference_inputs(&r);
    // Allow only even ids: greedy must pick the best even token at every step, and the hook sees its history.
    let mut seen = Vec::new();
    let mut only_even = |_row: usize, generated: &[u32], logits: &mut [f32]| {
        seen.push(generated.len());
        for (i, l) in logits.iter_mut().enumerate() {
            if i % 2 == 1 {
                *l = f32::NEG_INFINITY;
            }
        }
    };
    let g = generate(&model, &inputs, &GenerateConfig::greedy(5), Some(&mut only_even)).expect("generate");
    assert!(g.tokens[0].iter().all(|t| t % 2 == 0), "{:?}", g.tokens);
    assert_eq!(seen, vec![0, 1, 2, 3, 4]);
    // Reference greedy starts with 10, which is even, so step 0 agrees; 131 (odd) must be gone.
    assert_eq!(g.tokens[0][0], 10);
    assert!(!g.tokens[0].contains(&131));
    // EOS stops a row and keeps the stop token.
    let cfg = GenerateConfig { eos_token_ids: vec![10], ..GenerateConfig::greedy(8) };
    let g = generate(&model, &inputs, &cfg, None).expect("generate");
    assert_eq!(g.tokens[0], vec![10]);
}
