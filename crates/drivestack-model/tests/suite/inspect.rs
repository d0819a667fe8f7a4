//! `inspect hf` on the reference inputs writes the reference's numbers; the bench runs.

use crate::common::*;
use drivestack_model::inspect::{bench, bench_inputs, inspect_hf};
use drivestack_model::weights::{read_i64, read_safetensors};
use drivestack_model::{cpu_device, Qwen3Vl, Qwen3VlConfig};

#[test]
fn inspect_hf_writes_the_reference_outputs() {
    let r = reference();
    let model = Qwen3Vl::load_dir(&reference_dir().join("model"), &cpu_device()).expect("load");
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("out.safetensors");
    let new = inspect_hf(&model, &reference_dir().join("reference.safetensors"), &out, 8).expect("inspect");
    assert_eq!(new, vec![10, 10, 131, 131, 131, 131, 131, 131]);
    let got = read_safetensors(&out).expect("read");
    assert_close("logits", &got["logits"], &r["logits"], 1e-4);
    for i in 0..3 {
        let k = format!("text.layer.{i}.out");
        assert_close(&k, &got[&k], &r[&k], 1e-4);
    }
    for k in ["position_ids", "rope_deltas", "generate.sequences"] {
        assert_eq!(read_i64(&out, k).expect("read"), Some(reference_ints(k)), "{k}");
    }
}

#[test]
fn bench_runs_on_the_tiny_model() {
    let model = Qwen3Vl::load_dir(&reference_dir().join("model"), &cpu_device()).expect("load");
    let t = bench(&model, 1, 4).expect("bench");
    assert!(t.prefill_ms > 0.0 && t.decode_tokens_per_s > 0.0);
    let small = Qwen3VlConfig::preset("small").expect("small");
    let inputs = bench_inputs(&small);
    assert_eq!(inputs.image_grid_thw, vec![[1, 16, 28]]);
    assert_eq!(inputs.input_ids[0].len(), 40 + 2 + 112);
    assert_eq!(inputs.input_ids[0].iter().filter(|&&x| x == small.image_token_id).count(), 112);
}
