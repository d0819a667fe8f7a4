//! The model verbs end to end: `inspect hf` on the Hugging Face reference (tiny Qwen3-VL) gives the reference's
//! greedy tokens, bad requests are clear errors, `bench model` / `bench actor` print their measurements, and
//! `train sft` → `eval` runs end to end with the JSON the issue fixes.

#![cfg(feature = "model")]

mod common;

use common::{drivestack, ok};
use std::path::PathBuf;

fn reference() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../drivestack-model/tests/reference/qwen3vl-tiny")
}

fn json_lines(s: &str) -> Vec<serde_json::Value> {
    s.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"))).collect()
}

#[test]
fn inspect_hf_reproduces_the_reference_greedy_tokens() {
    let r = reference();
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("out.safetensors");
    let model = r.join("model");
    let inputs = r.join("reference.safetensors");
    let args = ["inspect", "hf", "--model", model.to_str().unwrap(), "--inputs", inputs.to_str().unwrap()];
    let stdout = ok(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
    // The tokens Hugging Face's greedy `generate` wrote into the reference.
    assert!(stdout.contains("greedy tokens [10, 10, 131, 131, 131, 131, 131, 131]"), "{stdout}");
    assert!(std::fs::metadata(&out).expect("written").len() > 1000);

    // --image without --prompt, and a prompt on a checkpoint without tokenizer.json: clear errors.
    let img = r.join("image.png");
    let bad = drivestack(&["inspect", "hf", "--model", model.to_str().unwrap(), "--image", img.to_str().unwrap()]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--image and --prompt"));
    let no_tok = drivestack(&[
        "inspect",
        "hf",
        "--model",
        model.to_str().unwrap(),
        "--image",
        img.to_str().unwrap(),
        "--prompt",
        "Where is the road?",
    ]);
    assert!(!no_tok.status.success());
    assert!(
        String::from_utf8_lossy(&no_tok.stderr).contains("tokenizer.json"),
        "{}",
        String::from_utf8_lossy(&no_tok.stderr)
    );
    let missing = drivestack(&["inspect", "hf", "--model", "/nonexistent/model", "--inputs", "x", "--out", "y"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/model"));
}

#[test]
fn bench_model_and_actor_print_their_measurements() {
    let model = reference().join("model");
    let lines = json_lines(&ok(&[
        "bench",
        "model",
        "--model",
        model.to_str().unwrap(),
        "--runs",
        "1",
        "--decode-tokens",
        "2",
        "--json",
    ]));
    let names: Vec<&str> = lines.iter().map(|l| l["bench"].as_str().unwrap()).collect();
    assert_eq!(names, ["prefill_small_t1", "decode_small_t1", "prefill_small_t2", "decode_small_t2"]);
    assert!(lines.iter().all(|l| l["value"].as_f64().is_some_and(|v| v > 0.0)));
    // The names are the preset's; the `model` field says a checkpoint was measured.
    assert!(lines.iter().all(|l| l["model"].as_str() == model.to_str()), "{lines:?}");

    let lines = json_lines(&ok(&["bench", "actor", "--preset", "tiny", "--runs", "1", "--json"]));
    let names: Vec<&str> = lines.iter().map(|l| l["bench"].as_str().unwrap()).collect();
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
    assert!(lines.iter().all(|l| l["unit"] == "ms" && l["value"].as_f64().is_some_and(|v| v > 0.0)));
    let bad = drivestack(&["bench", "actor", "--preset", "huge"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("huge"));
}

#[test]
fn train_sft_resumes_and_eval_prints_one_summary() {
    let tmp = tempfile::tempdir().expect("tmp");
    let data = tmp.path().join("world");
    let run = tmp.path().join("run");
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    ok(&["generate", "--out", d, "--logs", "3", "--seed", "5", "--images", "none"]);
    let train = [
        "train",
        "sft",
        "--dataset",
        d,
        "--out",
        r,
        "--preset",
        "tiny",
        "--steps",
        "2",
        "--workers",
        "1",
        "--val-split",
        "none",
        "--checkpoint-every",
        "1",
        "--json",
    ];
    let lines = json_lines(&ok(&train));
    assert_eq!(lines.len(), 2, "one metrics object per step");
    for (k, m) in lines.iter().enumerate() {
        assert_eq!(m["step"], k as u64 + 1);
        for key in ["lr", "loss", "ce_r", "ce_m", "l_mask", "l_attn", "grad_norm", "samples_per_s", "wall_s"] {
            assert!(m[key].is_number(), "step {k}: `{key}` is not a number: {m}");
        }
    }
    assert!(run.join("config.toml").is_file() && run.join("codebook").is_dir());
    // The same command on the finished run resumes at its last checkpoint and has nothing left to do.
    assert!(json_lines(&ok(&train)).is_empty());
    // Another seed on the same run directory is refused, naming the setting.
    let other = drivestack(&[&train[..], &["--seed", "9"]].concat());
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("seed"), "{}", String::from_utf8_lossy(&other.stderr));

    let stdout = ok(&["eval", "--checkpoint", r, "--dataset", d, "--json"]);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    let o = v.as_object().expect("one object");
    let keys = ["epdms", "pdms", "nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec", "scenes"];
    assert_eq!(o.len(), keys.len(), "{v}");
    for key in &keys[..11] {
        let x = o[*key].as_f64().unwrap_or_else(|| panic!("`{key}` is not a number: {v}"));
        assert!((0.0..=1.0).contains(&x), "`{key}` = {x}");
    }
    assert!(o["scenes"].as_u64().expect("scenes") > 0);
    // The per-token CSV lands in the run directory by default, one row per scene plus the header.
    let csv = std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv in the run directory");
    assert_eq!(csv.lines().count() as u64, o["scenes"].as_u64().unwrap() + 1);
    assert!(run.join("eval.txt").is_file());
    // Beside it, each scene's greedy plan: its 8 action tokens and the 8 poses they decode to.
    let plans = std::fs::read_to_string(run.join("plans.csv")).expect("plans.csv in the run directory");
    assert_eq!(plans.lines().next(), Some("token,tokens,poses"));
    assert_eq!(plans.lines().count(), csv.lines().count());
    for row in plans.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f.len(), 3, "{row}");
        assert_eq!(f[1].split(';').filter(|t| t.parse::<u32>().is_ok()).count(), 8, "{row}");
        let poses: Vec<&str> = f[2].split(';').collect();
        assert_eq!(poses.len(), 8, "{row}");
        assert!(poses.iter().all(|p| p.split(':').filter(|x| x.parse::<f64>().is_ok()).count() == 3), "{row}");
    }

    // With candidates: the summary stays the greedy plan's, next to the best-of-K oracle and the sampled
    // candidates' driving reward.
    let stdout = ok(&["eval", "--checkpoint", r, "--dataset", d, "--k", "3", "--json"]);
    let w: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    for key in keys {
        assert_eq!(w[key], v[key], "`{key}`: the greedy summary moved: {w}");
    }
    assert_eq!(w["k"], 3);
    let best = w["best_of_k"].as_object().expect("best_of_k is an object");
    assert_eq!(best.len(), keys.len(), "{w}");
    assert_eq!(best["scenes"], v["scenes"]);
    // The critic-free choices among the same candidates: the medoid and the mean, each a full summary.
    let consensus = w["consensus"].as_object().expect("consensus is an object");
    assert_eq!(consensus.keys().collect::<Vec<_>>(), ["mean of 3", "medoid of 3"], "{w}");
    assert!(consensus.values().all(|c| c["scenes"] == v["scenes"] && c["epdms"].as_f64().is_some()), "{w}");
    for key in ["sampled_driving_reward", "sampled_invalid_share"] {
        let x = w[key].as_f64().unwrap_or_else(|| panic!("`{key}` is not a number: {w}"));
        assert!((0.0..=1.0).contains(&x), "`{key}` = {x}");
    }
    // Grammar-masked sampling never writes an undecodable candidate.
    let stdout = ok(&["eval", "--checkpoint", r, "--dataset", d, "--k", "2", "--sample", "--grammar", "--json"]);
    let g: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(g["sampled_invalid_share"], 0.0, "{g}");
    let bad = drivestack(&["eval", "--checkpoint", r, "--dataset", d, "--k", "2", "--temperature", "0"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("temperature"));
    // `--k 0` is refused, not read as the greedy plan alone.
    let zero = drivestack(&["eval", "--checkpoint", r, "--dataset", d, "--k", "0"]);
    assert!(!zero.status.success() && String::from_utf8_lossy(&zero.stderr).contains("k 0"));

    // Stage 2 from the stage-1 run: one metrics object per step with every logged quantity; eval reads its run.
    let rft = tmp.path().join("rft");
    let rr = rft.to_str().unwrap();
    let stage2 = ["train", "rft", "--init", r, "--dataset", d, "--out", rr, "--steps", "2", "--batch", "2"];
    let lines = json_lines(&ok(&[&stage2[..], &["--workers", "1", "--json"]].concat()));
    assert_eq!(lines.len(), 2, "one metrics object per step");
    for m in &lines {
        for key in ["reward", "driving", "format"] {
            assert!(m[key]["mean"].is_number() && m[key]["std"].is_number(), "`{key}`: {m}");
        }
        for key in ["nc", "ttc", "dac", "ep", "c", "pdms"] {
            // Over the decodable candidates: null when none decoded.
            assert!(m[key].is_null() || m[key]["mean"].is_number(), "`{key}`: {m}");
        }
        for key in ["lr", "loss", "zero_advantage_share", "kl", "surrogate", "clip_fraction", "logprob"] {
            assert!(m[key].is_number(), "`{key}` is not a number: {m}");
        }
        for key in ["invalid_share", "tokens", "grad_norm", "observations_per_s", "wall_s"] {
            assert!(m[key].is_number(), "`{key}` is not a number: {m}");
        }
    }
    assert!(rft.join("codebook").is_dir());
    let stdout = ok(&["eval", "--checkpoint", rr, "--dataset", d, "--json"]);
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(e["scenes"], v["scenes"], "{e}");
    // A stage-1 directory that is not a run is refused, naming it.
    let bad = drivestack(&["train", "rft", "--init", d, "--dataset", d, "--out", rr, "--steps", "1"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("checkpoint"));

    // Stage 3 for the stage-1 run: candidate data kept in the run, one metrics object per step, a critic checkpoint.
    let critic = tmp.path().join("critic");
    let cr = critic.to_str().unwrap();
    let stage3 = ["train", "critic", "--actor", r, "--dataset", d, "--out", cr, "--steps", "2", "--stride", "4"];
    let lines = json_lines(&ok(&[&stage3[..], &["--min-gap", "0", "--json"]].concat()));
    assert_eq!(lines.len(), 2, "one metrics object per step");
    for m in &lines {
        for key in ["step", "lr", "loss", "score_loss", "refine_loss", "top1", "wall_s"] {
            assert!(m[key].is_number(), "`{key}` is not a number: {m}");
        }
    }
    assert!(critic.join("candidates/candidates.json").is_file());
    assert!(critic.join("checkpoints/step-000002/critic/critic.json").is_file());
    // eval plans a critic run with its critic: K = 4 by default, the oracle over the same candidates, the
    // per-scene choices in critic.csv.
    let ev = tmp.path().join("ev");
    let stdout = ok(&["eval", "--checkpoint", cr, "--dataset", d, "--json", "--out", ev.to_str().unwrap()]);
    let c: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(c["k"], 4, "{c}");
    assert_eq!(c["scenes"], v["scenes"], "{c}");
    for e in [&c["epdms"], &c["best_of_k"]["epdms"]] {
        assert!((0.0..=1.0).contains(&e.as_f64().expect("a number")), "{c}");
    }
    let choices = std::fs::read_to_string(ev.join("critic.csv")).expect("critic.csv");
    assert_eq!(choices.lines().count(), 1 + v["scenes"].as_u64().unwrap() as usize, "{choices}");
    assert!(choices.starts_with("token,candidates,chosen,refined,scores"));
    // One scene planned and explained: candidates with predicted and true scores, the choice, a picture.
    let token = choices.lines().nth(1).and_then(|l| l.split(',').next()).expect("a scene token").to_string();
    let picture = tmp.path().join("plan.png");
    let pic = picture.to_str().unwrap();
    let pl = ok(&["plan", "--checkpoint", cr, "--dataset", d, "--scene", &token, "--json", "--picture", pic]);
    let p: serde_json::Value = serde_json::from_str(pl.trim()).unwrap_or_else(|e| panic!("{e}: {pl}"));
    let cands = p["candidates"].as_array().expect("candidates");
    assert!(!cands.is_empty() && cands.len() <= 4, "{p}");
    assert_eq!(cands[0]["source"], "greedy", "{p}");
    for c in cands {
        for key in ["predicted", "pdms", "epdms"] {
            assert!((0.0..=1.0).contains(&c[key].as_f64().expect("a number")), "`{key}`: {p}");
        }
        assert_eq!(c["poses"].as_array().map(Vec::len), Some(8), "{p}");
    }
    assert!(p["chosen"].as_u64().expect("chosen") < cands.len() as u64 && p["refined"].is_boolean(), "{p}");
    assert_eq!(std::fs::read(&picture).expect("the picture")[..4], [0x89, b'P', b'N', b'G']);
    let bad = drivestack(&["plan", "--checkpoint", cr, "--dataset", d, "--scene", "nope"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("nope"));
    let table =
        ok(&["eval", "--checkpoint", cr, "--dataset", d, "--k", "2", "--no-refine", "--out", ev.to_str().unwrap()]);
    assert!(table.contains("actor + critic (K=2)") && table.contains("actor (greedy)"), "{table}");
    assert!(table.contains(", 0 a refined one"), "{table}");
    // The Fig. S1 sweep: K = 1, 2 with refinement off and on, the oracle per K and the baselines.
    let sw = tmp.path().join("sweep");
    let stdout =
        ok(&["eval", "--checkpoint", cr, "--dataset", d, "--sweep-k", "2", "--json", "--out", sw.to_str().unwrap()]);
    let s: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    let rows = s["sweep"].as_array().expect("rows");
    let settings: Vec<(u64, bool)> =
        rows.iter().map(|r| (r["k"].as_u64().unwrap(), r["refine"].as_bool().unwrap())).collect();
    assert_eq!(settings, [(1, false), (1, true), (2, false), (2, true)], "{s}");
    for r in rows {
        for key in ["epdms", "oracle_epdms", "refined_share"] {
            assert!((0.0..=1.0).contains(&r[key].as_f64().expect("a number")), "`{key}`: {s}");
        }
        assert!(r["latency_ms"].as_f64().expect("latency") > 0.0, "{s}");
    }
    // Without refinement nothing is refined; K = 1's oracle is its one candidate, the greedy plan.
    assert!(rows.iter().filter(|r| r["refine"] == false).all(|r| r["refined_share"] == 0.0), "{s}");
    assert_eq!(rows[0]["epdms"], rows[0]["oracle_epdms"], "{s}");
    assert_eq!(s["baselines"].as_object().map(|b| b.len()), Some(4), "{s}");
    let csv = std::fs::read_to_string(sw.join("sweep.csv")).expect("sweep.csv");
    assert_eq!(csv.lines().count(), 5, "{csv}");
    let bad = drivestack(&["eval", "--checkpoint", r, "--dataset", d, "--sweep-k"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("critic run"));
    // bench plan times the critic run's heads and actor.
    let bench = json_lines(&ok(&["bench", "plan", "--checkpoint", cr, "--runs", "1", "--json"]));
    let names: Vec<&str> = bench.iter().map(|m| m["bench"].as_str().expect("a name")).collect();
    assert_eq!(names, ["plan_first_candidate", "plan_further_candidate", "plan_score", "plan_refine", "plan_total_k4"]);
    assert!(bench.iter().all(|m| m["checkpoint"].as_str().is_some_and(|c| c.contains("step-000002"))), "{bench:?}");
    let bad = drivestack(&["bench", "plan", "--checkpoint", r, "--runs", "1"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("not a critic run"));
    let bad = drivestack(&["train", "critic", "--actor", d, "--dataset", d, "--out", cr, "--steps", "1"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("checkpoint"));
    let bad = drivestack(&[&stage3[..], &["--min-gap", "2"]].concat());
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("min_gap"));
}

#[test]
fn the_demo_trains_the_three_stages_writes_its_report_and_resumes() {
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = tmp.path().join("demo");
    let d = dir.to_str().unwrap();
    let args = ["demo", "--preset", "tiny", "--logs", "3", "--steps", "3", "--pictures", "1", "--out", d];
    let first = ok(&args);
    for stage in ["[1/6] the world", "[2/6] stage 1", "[3/6] stage 2", "[4/6] stage 3", "[5/6]", "[6/6]"] {
        assert!(first.contains(stage), "`{stage}` missing: {first}");
    }
    // Every stage's run, evaluation and picture is there.
    for f in ["pipeline.json", "results.json", "report.html", "report.md", "benchmark.md", "stats.txt"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    for run in ["stage1", "stage2", "stage3"] {
        assert!(dir.join(run).join("checkpoints/latest").is_file(), "{run} has no checkpoint");
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).expect("results")).expect("json");
    let rows = results["rows"].as_array().expect("rows");
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().expect("a name")).collect();
    for want in ["expert", "constant-velocity", "pdm-closed", "ego-knn", "Stage 1", "Stage 2", "Stage 3: critic's"] {
        assert!(names.iter().any(|n| n.starts_with(want)), "no `{want}` row: {names:?}");
    }
    assert!(names.iter().any(|n| n.ends_with("with refinement")), "{names:?}");
    for r in rows {
        let epdms = r["scores"]["EPDMS"].as_f64().expect("an EPDMS");
        assert!((0.0..=1.0).contains(&epdms), "{r}");
        for (k, v) in r["scores"].as_object().expect("scores") {
            if let Some(x) = v.as_f64() {
                assert!((0.0..=1.0).contains(&x), "{k} of {r}");
            }
        }
    }
    // The HTML: one <tr> per result row in the results table, every picture a file beside it.
    let html = std::fs::read_to_string(dir.join("report.html")).expect("html");
    for n in &names {
        assert!(html.contains(&format!("<tr><td>{}</td>", n.replace('\'', "&#39;"))), "no row for {n}");
    }
    let srcs: Vec<&str> = html.split("<img src=\"").skip(1).filter_map(|s| s.split('"').next()).collect();
    for kind in ["curve_stage1_loss.svg", "curve_stage2_reward.svg", "curve_stage3.svg", "candidates_", "attention_"] {
        assert!(srcs.iter().any(|s| s.starts_with(kind)), "no {kind} picture: {srcs:?}");
    }
    for s in &srcs {
        assert!(!s.contains('/') && dir.join(s).is_file(), "{s} is not a file beside the report");
    }
    // A second run reuses every stage and gives the same table.
    let again = ok(&args);
    assert!(again.contains("resuming the demo") && again.contains("stage 1: SFT"), "{again}");
    assert!(!again.contains("trained "), "no stage trained again: {again}");
    let results2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).expect("results")).expect("json");
    assert_eq!(results, results2);
    // Other settings on the same directory are refused, naming them; --force starts over.
    let bad = drivestack(&["demo", "--preset", "tiny", "--logs", "4", "--steps", "3", "--out", d]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("--logs 3 (stored) against 4"), "{err}");
    // --force empties a demo directory only, never another one.
    let other = tmp.path().join("notes");
    std::fs::create_dir_all(&other).expect("dir");
    std::fs::write(other.join("keep.txt"), "mine").expect("file");
    let bad = drivestack(&[
        "demo",
        "--preset",
        "tiny",
        "--logs",
        "3",
        "--steps",
        "3",
        "--force",
        "--out",
        other.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("not a demo directory"), "{err}");
    assert!(other.join("keep.txt").is_file());
}
