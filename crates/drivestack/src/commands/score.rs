//! `drivestack score …` (one metric cache, or a planner on a dataset) and `drivestack bench score`.

use crate::bench::{time_runs, Measurement};
use crate::cli::{BenchScoreArgs, Metric, Planner, ScoreArgs};
use anyhow::{anyhow, bail, Context, Result};
use drivestack_pdm::baselines::{train_scenes, Baseline};
use drivestack_pdm::evaluate::{evaluate, summary_table, SceneSet, SUMMARY_COLUMNS};
use drivestack_pdm::{MetricCache, PreparedCache, V1Result, V2Options, V2Result};
use drivestack_scene::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

/// `drivestack score`: dispatches on `--cache` / `--dataset`.
pub fn run(args: &ScoreArgs) -> Result<ExitCode> {
    match (&args.cache, &args.dataset) {
        (Some(c), None) => score_cache(args, c),
        (None, Some(d)) => score_dataset(args, d),
        _ => bail!("give exactly one of --cache FILE or --dataset DIR"),
    }
}

fn v2_json(r: &V2Result, states: bool) -> Value {
    let s = &r.scores;
    let mut v = json!({"nc": s.nc, "dac": s.dac, "ddc": s.ddc, "tlc": s.tlc, "ep": s.ep, "ttc": s.ttc, "lk": s.lk,
        "hc": s.hc, "ec": r.ec, "c": null, "score": r.epdms});
    if states {
        v["states"] = json!(r.states);
    }
    v
}

fn v1_json(r: &V1Result, states: bool) -> Value {
    let mut v = json!({"nc": r.nc, "dac": r.dac, "ddc": r.ddc, "tlc": null, "ep": r.ep, "ttc": r.ttc, "lk": null,
        "hc": null, "ec": null, "c": r.c, "score": r.pdms});
    if states {
        v["states"] = json!(r.states);
    }
    v
}

fn score_cache(args: &ScoreArgs, path: &Path) -> Result<ExitCode> {
    let mut cache = MetricCache::read(path)?;
    if let Some(p) = &args.prev {
        let mut prev = MetricCache::read(p)?;
        prev.prev = None;
        cache.prev = Some(Box::new(prev));
    }
    let trajectories: Vec<Vec<[f64; 3]>> = match &args.trajectories {
        Some(t) => {
            let s = std::fs::read_to_string(t).with_context(|| format!("reading {}", t.display()))?;
            serde_json::from_str(&s).with_context(|| format!("{}: a JSON list of 8 × [x, y, heading]", t.display()))?
        }
        None => vec![cache.trajectory.clone()],
    };
    let prepared = PreparedCache::new(&cache)?;
    let rows: Vec<Value> = match args.metric {
        Metric::V2 => prepared
            .score_v2_batch(&trajectories, V2Options { human_filter: !args.no_human_filter })?
            .iter()
            .map(|r| v2_json(r, args.states))
            .collect(),
        Metric::V1 => prepared.score_v1_batch(&trajectories)?.iter().map(|r| v1_json(r, args.states)).collect(),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        for r in &rows {
            writeln!(out, "{r}")?;
        }
    } else {
        let keys = ["nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec", "c", "score"];
        writeln!(out, "{:>4} {}", "#", keys.iter().map(|k| format!("{:>7}", k.to_uppercase())).collect::<String>())?;
        for (i, r) in rows.iter().enumerate() {
            let cells: String = keys
                .iter()
                .map(|k| match r[*k].as_f64() {
                    Some(v) => format!("{v:>7.4}"),
                    None => format!("{:>7}", "-"),
                })
                .collect();
            writeln!(out, "{i:>4} {cells}")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn baseline(planner: Planner) -> Baseline {
    match planner {
        Planner::Expert => Baseline::Expert,
        Planner::ConstantVelocity => Baseline::ConstantVelocity,
        Planner::PdmClosed => Baseline::PdmClosed,
        Planner::EgoKnn => Baseline::EgoKnn,
    }
}

/// A progress bar of `len` steps whose message names the phase.
pub fn progress_bar(len: u64, msg: &'static str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed_precise}]").expect("a valid template"),
    );
    bar.set_message(msg);
    bar
}

fn score_dataset(args: &ScoreArgs, dir: &Path) -> Result<ExitCode> {
    let ds = Dataset::open(dir)?;
    let split = args.split.as_str();
    let set = SceneSet::load(&ds, Some(split)).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    if set.scenes.is_empty() {
        bail!("split `{split}` of {} has no scenes", dir.display());
    }
    let baseline = baseline(args.planner);
    // Only ego-knn learns, from the train split.
    let train = match baseline {
        Baseline::EgoKnn => train_scenes(&ds).map_err(|e| anyhow!("{}: {e}", dir.display()))?,
        _ => Vec::new(),
    };
    let planner = baseline.planner(&train, args.knn).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let bar = progress_bar(2 * set.scenes.len() as u64, "scoring");
    let opts = V2Options { human_filter: !args.no_human_filter };
    let scores = evaluate(&set, &[planner.as_ref()], opts, &|| bar.inc(1)).remove(0);
    bar.finish_and_clear();
    let summary = scores.summary();
    if args.metric == Metric::V1 && summary.pdms_v1.is_none() {
        bail!("--metric v1 needs 5 s of agent futures (10 future frames); no scene of split `{split}` has them");
    }
    let csv_path = match &args.csv {
        Some(p) => p.clone(),
        None => std::env::temp_dir().join(format!("drivestack-score-{}-{split}.csv", baseline.cli_name())),
    };
    // navsim writes one CSV per metric version: v1's columns are PDMS and its sub-scores.
    let csv = if args.metric == Metric::V1 { scores.to_csv_v1() } else { scores.to_csv() };
    drivestack_scene::dataset::write_atomically(&csv_path, csv.as_bytes())
        .with_context(|| format!("writing {}", csv_path.display()))?;
    if args.json {
        let values = summary.means.columns();
        let mut v = json!({"planner": baseline.cli_name(), "split": split, "scenes": summary.scenes,
            "scored": summary.scored, "csv": csv_path, "pdms_v1": summary.pdms_v1, "scored_v1": summary.scored_v1});
        for (k, x) in SUMMARY_COLUMNS.iter().zip(&values) {
            v[k.to_lowercase()] = json!(x);
        }
        println!("{v}");
    } else {
        // The table says how many scenes were scored when some were not.
        println!("planner {} on {} ({split}), {} scenes", baseline.cli_name(), dir.display(), summary.scenes);
        print!("{}", summary_table(&[(baseline.cli_name(), &summary)]));
        println!("per-token CSV: {}", csv_path.display());
    }
    let errors: Vec<_> = scores.rows.iter().filter_map(|r| r.error.as_ref().map(|e| (&r.token, e))).collect();
    for (token, e) in &errors {
        eprintln!("{token}: {e}");
    }
    Ok(if errors.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(2) })
}

/// `drivestack bench score`: `score_batch_256` (proposals/s) and `score_single_human_filter` (ms), on the
/// scorer crate's benchmark cache.
pub fn bench(args: &BenchScoreArgs) -> Result<ExitCode> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let cache = drivestack_pdm::bench::bench_cache();
    let proposals = drivestack_pdm::bench::bench_proposals(256);
    let opts = V2Options { human_filter: true };
    let times = time_runs(1, args.runs, || -> Result<()> {
        let p = PreparedCache::new(&cache)?;
        std::hint::black_box(p.score_v2_batch(&proposals, opts)?);
        Ok(())
    })?;
    let rates: Vec<f64> = times.iter().map(|t| 256.0 / t).collect();
    Measurement::from_values("score_batch_256", "proposals/s", &rates)
        .with("threads", rayon::current_num_threads())
        .with("official_proposals_per_s_2_cores", 140)
        .print(args.json);
    const SINGLE: usize = 50;
    let times = time_runs(1, args.runs, || -> Result<()> {
        for _ in 0..SINGLE {
            let p = PreparedCache::new(&cache)?;
            std::hint::black_box(p.score_v2(&cache.trajectory, opts)?);
        }
        Ok(())
    })?;
    let ms: Vec<f64> = times.iter().map(|t| t * 1e3 / SINGLE as f64).collect();
    Measurement::from_values("score_single_human_filter", "ms", &ms).with("official_ms", 60).print(args.json);
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_cli_planner_names_are_the_scorer_names() {
        use clap::ValueEnum;
        for p in crate::cli::Planner::value_variants() {
            let name = p.to_possible_value().expect("visible");
            assert_eq!(name.get_name(), super::baseline(*p).cli_name(), "{p:?}");
        }
    }
}
