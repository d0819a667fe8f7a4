//! `drivestack score …` (one metric cache, or a planner on a dataset) and `drivestack bench score`.

use crate::bench::{time_runs, Measurement};
use crate::cli::{BenchScoreArgs, Metric, Planner, ScoreArgs};
use anyhow::{bail, Context, Result};
use drivestack_pdm::{MetricCache, PreparedCache, V1Result, V2Options, V2Result};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::geom::Pose2;
use drivestack_scene::Map;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};
use std::collections::BTreeMap;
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

/// A planner's 8-pose ego-local plan for a scene's metric cache.
fn planner_trajectory(planner: Planner, cache: &MetricCache) -> Vec<[f64; 3]> {
    match planner {
        Planner::Expert => cache.trajectory.clone(),
        Planner::ConstantVelocity => {
            let v = cache.ego.vx.hypot(cache.ego.vy);
            (1..=8).map(|k| [v * 0.5 * k as f64, 0.0, 0.0]).collect()
        }
        Planner::PdmClosed => {
            let origin = Pose2::new(cache.ego.x, cache.ego.y, cache.ego.heading);
            (1..=8)
                .map(|k| {
                    let r = cache.pdm_reference[(5 * k).min(cache.pdm_reference.len() - 1)];
                    let p = origin.relative(Pose2::new(r[1], r[2], r[3]));
                    [p.x, p.y, p.heading]
                })
                .collect()
        }
    }
}

struct Row {
    token: String,
    result: Option<V2Result>,
    /// PDMS (v1), when the scene has 5 s of agent futures (10 future frames).
    pdms_v1: Option<f64>,
    error: Option<String>,
}

fn score_dataset(args: &ScoreArgs, dir: &Path) -> Result<ExitCode> {
    let ds = Dataset::open(dir)?;
    let split = args.split.as_str();
    let tokens: Vec<String> = ds.scene_tokens(Some(split))?.into_iter().map(String::from).collect();
    if tokens.is_empty() {
        bail!("split `{split}` of {} has no scenes", dir.display());
    }
    let mut maps: BTreeMap<String, Map> = BTreeMap::new();
    let mut scenes = Vec::with_capacity(tokens.len());
    for t in &tokens {
        let s = ds.scene(t)?;
        if !maps.contains_key(&s.map_name) {
            maps.insert(s.map_name.clone(), Map::new(ds.load_map(&s.map_name)?));
        }
        scenes.push(s);
    }
    let bar = ProgressBar::new(2 * scenes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed_precise}]").expect("a valid template"),
    );
    bar.set_message("caching");
    let caches: Vec<Result<MetricCache, String>> = scenes
        .par_iter()
        .map(|s| {
            let r = MetricCache::from_scene(s, &maps[&s.map_name]).map_err(|e| e.to_string()).map(|mut c| {
                c.trajectory = planner_trajectory(args.planner, &c);
                c
            });
            bar.inc(1);
            r
        })
        .collect();
    // EC pairs each scene with the scene of the previous frame of its log, when the split has it.
    let index: BTreeMap<&str, usize> = scenes.iter().enumerate().map(|(i, s)| (s.token.as_str(), i)).collect();
    bar.set_message("scoring");
    let opts = V2Options { human_filter: !args.no_human_filter };
    let rows: Vec<Row> = scenes
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let token = s.token.clone();
            let row = match &caches[i] {
                Err(e) => Row { token, result: None, pdms_v1: None, error: Some(e.clone()) },
                Ok(c) => {
                    let mut c = c.clone();
                    let ci = s.current_index();
                    let prev = ci.checked_sub(1).and_then(|p| index.get(s.frames[p].token.as_str()));
                    if let Some(Ok(p)) = prev.map(|&p| &caches[p]) {
                        c.prev = Some(Box::new(MetricCache { prev: None, ..p.clone() }));
                    }
                    let scored = PreparedCache::new(&c).and_then(|p| {
                        let v1 = if c.has_v1_horizon() { Some(p.score_v1(&c.trajectory)?.pdms) } else { None };
                        Ok((p.score_v2(&c.trajectory, opts)?, v1))
                    });
                    match scored {
                        Ok((r, v1)) => Row { token, result: Some(r), pdms_v1: v1, error: None },
                        Err(e) => Row { token, result: None, pdms_v1: None, error: Some(e.to_string()) },
                    }
                }
            };
            bar.inc(1);
            row
        })
        .collect();
    bar.finish_and_clear();

    // navsim's per-token CSV columns (one-stage EPDMS run), in its order.
    let mut csv = ["token", "valid"]
        .iter()
        .chain(drivestack_pdm::two_stage::StageScores::NAMES.iter())
        .copied()
        .collect::<Vec<_>>()
        .join(",")
        + "\n";
    let mut sums = [0.0f64; 10];
    let (mut n, mut n_ec) = (0usize, 0usize);
    for r in &rows {
        match &r.result {
            Some(v) => {
                let s = &v.scores;
                let vals = [s.nc, s.dac, s.ddc, s.tlc, s.ep, s.ttc, s.lk, s.hc];
                for (acc, x) in sums.iter_mut().zip(vals) {
                    *acc += x;
                }
                if let Some(ec) = v.ec {
                    sums[8] += ec;
                    n_ec += 1;
                }
                sums[9] += v.epdms;
                n += 1;
                let ec = v.ec.map(|e| e.to_string()).unwrap_or_default();
                let cells: Vec<String> = vals.iter().map(|x| x.to_string()).collect();
                csv += &format!("{},True,{},{ec},{}\n", r.token, cells.join(","), v.epdms);
            }
            None => csv += &format!("{},False,,,,,,,,,,\n", r.token),
        }
    }
    let v1: Vec<f64> = rows.iter().filter_map(|r| r.pdms_v1).collect();
    let pdms_v1 = if v1.is_empty() { None } else { Some(v1.iter().sum::<f64>() / v1.len() as f64) };
    if args.metric == Metric::V1 && pdms_v1.is_none() {
        bail!("--metric v1 needs 5 s of agent futures (10 future frames); no scene of split `{split}` has them");
    }
    let mean = |i: usize| if n == 0 { f64::NAN } else { sums[i] / n as f64 };
    let ec_mean = if n_ec == 0 { f64::NAN } else { sums[8] / n_ec as f64 };
    let csv_path = match &args.csv {
        Some(p) => p.clone(),
        None => std::env::temp_dir().join(format!("drivestack-score-{}-{split}.csv", args.planner.name())),
    };
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    let names = ["NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS"];
    let values: Vec<f64> = (0..10).map(|i| if i == 8 { ec_mean } else { mean(i) }).collect();
    let errors: Vec<&Row> = rows.iter().filter(|r| r.error.is_some()).collect();
    if args.json {
        let mut v = json!({"planner": args.planner.name(), "split": split, "scenes": rows.len(), "scored": n,
            "csv": csv_path, "pdms_v1": pdms_v1, "scored_v1": v1.len()});
        for (k, x) in names.iter().zip(&values) {
            v[k.to_lowercase()] = json!(x);
        }
        println!("{v}");
    } else {
        println!("planner {} on {} ({split}): {n} of {} scenes scored", args.planner.name(), dir.display(), rows.len());
        println!("{:<18}{}{:>8}", "Method", names.iter().map(|k| format!("{k:>7}")).collect::<String>(), "PDMS");
        let cells: String = values.iter().map(|x| format!("{:>7.1}", 100.0 * x)).collect();
        let pdms = pdms_v1.map_or_else(|| "-".to_string(), |p| format!("{:.1}", 100.0 * p));
        println!("{:<18}{cells}{pdms:>8}", args.planner.name());
        if pdms_v1.is_none() {
            println!("(PDMS v1 needs 5 s of agent futures: scenes with 10 future frames; these have fewer.)");
        } else {
            println!("(PDMS v1 over the {} scenes with 5 s of agent futures.)", v1.len());
        }
        println!("(EC over {n_ec} scenes with a previous frame.)");
        println!("per-token CSV: {}", csv_path.display());
    }
    for r in &errors {
        eprintln!("{}: {}", r.token, r.error.as_deref().unwrap_or_default());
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
