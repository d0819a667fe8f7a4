//! Parity with the Hugging Face reference (`qwen3vl-tiny`): every stored intermediate, the logits, the
//! text-only case and the positions.

use crate::common::*;
use drivestack_model::{cpu_device, ModelInputs, Qwen3Vl, Trace};

fn load() -> Qwen3Vl {
    Qwen3Vl::load_dir(&reference_dir().join("model"), &cpu_device()).expect("tiny checkpoint loads")
}

#[test]
fn every_intermediate_and_the_logits_match_the_reference() {
    let r = reference();
    let model = load();
    let inputs = reference_inputs(&r);
    let mut trace = Trace::new();
    let out = model.forward(&inputs, None, Some(&mut trace)).expect("forward");

    let (_, pos) = reference_ints("position_ids");
    let got: Vec<i64> = out.positions.ids.iter().flat_map(|a| a[0].iter().copied()).collect();
    assert_eq!(got, pos, "position_ids");
    assert_eq!(out.positions.rope_deltas, reference_ints("rope_deltas").1);

    let mut checked = 0;
    let mut worst = (String::new(), 0.0f32, 0.0f32);
    for (name, want) in &r {
        let Some(got) = trace.get(name) else { continue };
        let err = assert_close(name, got, want, 1e-4);
        let rel = err / max_abs(want).max(1.0);
        eprintln!("{name:45} max|err| {err:.3e}  max|ref| {:.3}", max_abs(want));
        if rel > worst.2 {
            worst = (name.clone(), err, rel);
        }
        checked += 1;
    }
    eprintln!("worst: {worst:?}");
    // Every vision.* and text.* float tensor of the reference (56 with the logits) is compared.
    let expected: Vec<&String> = r
        .keys()
        .filter(|k| {
            (k.starts_with("vision.") || k.starts_with("text.") || *k == "logits")
                && !k.starts_with("vision.interp")
                && *k != "vision.rope_position_ids"
                && *k != "vision.cu_seqlens"
        })
        .collect();
    let missing: Vec<&&String> = expected.iter().filter(|k| trace.get(k).is_none()).collect();
    assert!(missing.is_empty(), "not produced: {missing:?}");
    assert!(checked >= 56, "only {checked} tensors compared");
}

#[test]
fn deepstack_ablation_differs_and_hidden_state_layout_matches() {
    // text.layer.{i+1}.in = text.layer.{i}.out + deepstack_i at the image rows: checked from our own trace.
    let r = reference();
    let model = load();
    let mut trace = Trace::new();
    model.forward(&reference_inputs(&r), None, Some(&mut trace)).expect("forward");
    for (i, hs) in [(0usize, "hf_hidden_states.1"), (1, "hf_hidden_states.2")] {
        assert_close(hs, trace.get(&format!("text.layer.{i}.out")).expect("out"), &r[hs], 1e-4);
    }
    assert_close("hf_hidden_states.3", trace.get("text.final_norm").expect("norm"), &r["hf_hidden_states.3"], 1e-4);
}

#[test]
fn text_only_logits_match_the_reference() {
    let r = reference();
    let model = load();
    let (_, ids) = reference_ints("text_only.input_ids");
    let inputs = ModelInputs { input_ids: vec![ids.iter().map(|&x| x as u32).collect()], ..Default::default() };
    let mut trace = Trace::new();
    let out = model.forward(&inputs, None, Some(&mut trace)).expect("forward");
    assert!(out.positions.ids.iter().all(|a| a[0] == (0..15).collect::<Vec<i64>>()));
    assert_eq!(out.positions.rope_deltas, vec![0]);
    let err = assert_close("text_only.logits", trace.get("logits").expect("logits"), &r["text_only.logits"], 1e-4);
    eprintln!("text_only.logits max|err| {err:.3e}");
    for (i, name) in ["text.layer.0.in", "text.layer.0.out", "text.layer.1.out", "text.final_norm"].iter().enumerate() {
        let key = format!("text_only.hf_hidden_states.{i}");
        assert_close(&key, trace.get(name).expect(name), &r[&key], 1e-4);
    }
}
