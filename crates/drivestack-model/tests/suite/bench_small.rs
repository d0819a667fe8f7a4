//! The `small` preset bench (ignored by default: run with `--ignored --nocapture`).

use drivestack_model::cpu_device;
use drivestack_model::inspect::{bench, bench_model};

#[test]
#[ignore = "a benchmark, not a check"]
fn bench_small_preset() {
    let model = bench_model(None, &cpu_device()).expect("small model");
    let t = bench(&model, 3, 16).expect("bench");
    eprintln!(
        "prefill_small: {:.1} ms ({} tokens), decode_small: {:.1} tokens/s, runs {}",
        t.prefill_ms, t.prompt_tokens, t.decode_tokens_per_s, t.runs
    );
    assert!(t.prefill_ms > 0.0);
}
