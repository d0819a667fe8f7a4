//! `drivestack score …` (one metric cache, or a planner on a dataset) and `drivestack bench score`.

use crate::bench::{time_runs, Measurement};
use crate::cli::{BenchScoreArgs, Metric, Planner, ScoreArgs};
use anyhow::{anyhow, bail, Context, Result};
use drivestack_pdm::evaluate::{evaluate, BaselinePlanner, SceneSet, Summary};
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

fn baseline(planner: Planner) -> BaselinePlanner {
    match planner {
        Planner::Expert => BaselinePlanner::Expert,
        Planner::ConstantVelocity => BaselinePlanner::ConstantVelocity,
        Planner::PdmClosed => BaselinePlanner::PdmClosed,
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

/// The summary columns, in the order of the paper's Table I.
const COLUMNS: [&str; 10] = ["NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS"];

/// The paper's Table I layout: one line per planner with every sub-score and EPDMS in percent, then PDMS (v1)
/// where the scenes have 5 s of agent futures, and notes on what each mean is over.
pub fn summary_table(rows: &[(&str, &Summary)]) -> String {
    let mut t =
        format!("{:<18}{}{:>8}\n", "Method", COLUMNS.iter().map(|k| format!("{k:>7}")).collect::<String>(), "PDMS");
    for (name, s) in rows {
        let cells: String = s.means.columns().iter().map(|x| format!("{:>7.1}", 100.0 * x)).collect();
        let pdms = s.pdms_v1.map_or_else(|| "-".to_string(), |p| format!("{:.1}", 100.0 * p));
        t += &format!("{name:<18}{cells}{pdms:>8}\n");
    }
    if let Some((_, s)) = rows.first() {
        match s.pdms_v1 {
            None => t += "(PDMS v1 needs 5 s of agent futures: scenes with 10 future frames; these have fewer.)\n",
            Some(_) => t += &format!("(PDMS v1 over the {} scenes with 5 s of agent futures.)\n", s.scored_v1),
        }
        t += &format!("(EC over the {} scenes with a previous frame.)\n", s.scored_ec);
    }
    for (name, s) in rows.iter().filter(|(_, s)| s.scored < s.scenes) {
        t += &format!(
            "({name}: {} of {} scenes scored; the others failed to plan or score: valid = False in its CSV.)\n",
            s.scored, s.scenes
        );
    }
    t
}

fn score_dataset(args: &ScoreArgs, dir: &Path) -> Result<ExitCode> {
    let ds = Dataset::open(dir)?;
    let split = args.split.as_str();
    let set = SceneSet::load(&ds, Some(split)).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    if set.scenes.is_empty() {
        bail!("split `{split}` of {} has no scenes", dir.display());
    }
    let planner = baseline(args.planner);
    let bar = progress_bar(2 * set.scenes.len() as u64, "scoring");
    let opts = V2Options { human_filter: !args.no_human_filter };
    let scores = evaluate(&set, &[&planner], opts, &|| bar.inc(1)).remove(0);
    bar.finish_and_clear();
    let summary = scores.summary();
    if args.metric == Metric::V1 && summary.pdms_v1.is_none() {
        bail!("--metric v1 needs 5 s of agent futures (10 future frames); no scene of split `{split}` has them");
    }
    let csv_path = match &args.csv {
        Some(p) => p.clone(),
        None => std::env::temp_dir().join(format!("drivestack-score-{}-{split}.csv", planner.cli_name())),
    };
    std::fs::write(&csv_path, scores.to_csv()).with_context(|| format!("writing {}", csv_path.display()))?;
    if args.json {
        let values = summary.means.columns();
        let mut v = json!({"planner": planner.cli_name(), "split": split, "scenes": summary.scenes,
            "scored": summary.scored, "csv": csv_path, "pdms_v1": summary.pdms_v1, "scored_v1": summary.scored_v1});
        for (k, x) in COLUMNS.iter().zip(&values) {
            v[k.to_lowercase()] = json!(x);
        }
        println!("{v}");
    } else {
        // The table says how many scenes were scored when some were not.
        println!("planner {} on {} ({split}), {} scenes", planner.cli_name(), dir.display(), summary.scenes);
        print!("{}", summary_table(&[(planner.cli_name(), &summary)]));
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
    use super::summary_table;
    use drivestack_pdm::evaluate::Summary;
    use drivestack_pdm::two_stage::StageScores;

    fn summary(scenes: usize, scored: usize) -> Summary {
        let m = StageScores {
            nc: 1.0,
            dac: 1.0,
            ddc: 1.0,
            tlc: 1.0,
            ep: 0.5,
            ttc: 1.0,
            lk: 1.0,
            hc: 1.0,
            ec: 1.0,
            score: 0.9,
        };
        Summary { scenes, scored, means: m, scored_ec: 0, pdms_v1: None, scored_v1: 0 }
    }

    #[test]
    fn the_cli_planner_names_are_the_scorer_names() {
        use clap::ValueEnum;
        for p in crate::cli::Planner::value_variants() {
            let name = p.to_possible_value().expect("visible");
            assert_eq!(name.get_name(), super::baseline(*p).cli_name(), "{p:?}");
        }
    }

    #[test]
    fn the_table_says_when_a_planner_left_scenes_unscored() {
        let (all, some) = (summary(4, 4), summary(4, 3));
        let t = summary_table(&[("a", &all), ("b", &some)]);
        assert!(t.contains("(b: 3 of 4 scenes scored;"), "{t}");
        assert!(!t.contains("(a:"), "{t}");
        assert!(t.lines().nth(1).is_some_and(|l| l.starts_with("a ") && l.contains("90.0")), "{t}");
    }
}
