//! `drivestack navsim import|cache`: real NAVSIM data (OpenScene logs, nuPlan GPKG maps, sensor blobs) into a
//! DriveStack dataset, and metric caches of a dataset's scenes in the scorer's interchange JSON.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use drivestack_navsim::cache::cache_dataset;
use drivestack_navsim::import::{import_dataset, ImportOptions};
use drivestack_navsim::SceneFilter;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Subcommand)]
pub enum NavsimCommand {
    /// Import NAVSIM logs (navsim_logs/<split>), nuPlan maps and sensor blobs (sensor_blobs/<split>) into a
    /// DriveStack dataset.
    Import(ImportArgs),
    /// Build one metric cache `<token>.json` per scene of a dataset, in parallel; unchanged inputs are skipped.
    Cache(CacheArgs),
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Directory of OpenScene log pickles (`navsim_logs/<split>`).
    #[arg(long)]
    pub logs: PathBuf,
    /// nuPlan maps root (holding nuplan-maps-v1.0.json).
    #[arg(long)]
    pub maps: PathBuf,
    /// Sensor blobs of the split (`sensor_blobs/<split>`); camera JPEGs are copied into the dataset.
    #[arg(long)]
    pub sensors: Option<PathBuf>,
    /// navsim scene filter yaml (default: navtest's 4 + 10 frames, every frame, with a route).
    #[arg(long)]
    pub filter: Option<PathBuf>,
    /// Split name in the dataset (default: the logs directory's name).
    #[arg(long)]
    pub split: Option<String>,
    /// Output dataset directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing dataset in `--out`.
    #[arg(long)]
    pub overwrite: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct CacheArgs {
    /// Dataset directory (written by `drivestack navsim import` or `drivestack generate`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output directory: one `<token>.json` (+ `<token>.inputs`, the hash of its inputs) per scene.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs a `navsim` subcommand.
pub fn run(c: &NavsimCommand) -> Result<ExitCode> {
    match c {
        NavsimCommand::Import(a) => import(a),
        NavsimCommand::Cache(a) => cache(a),
    }
}

fn import(a: &ImportArgs) -> Result<ExitCode> {
    let filter = match &a.filter {
        Some(p) => SceneFilter::read_yaml(p)?,
        None => SceneFilter::navtest(),
    };
    let opts = ImportOptions {
        logs: a.logs.clone(),
        maps: a.maps.clone(),
        sensors: a.sensors.clone(),
        filter,
        split: a.split.clone(),
    };
    let manifest = import_dataset(&opts, &a.out, a.overwrite)
        .with_context(|| format!("importing {} into {}", a.logs.display(), a.out.display()))?;
    if a.json {
        println!("{}", serde_json::json!({ "dataset": a.out, "scenes": manifest.counts.scenes }));
    } else {
        println!("imported {} scenes into {}", manifest.counts.scenes, a.out.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn cache(a: &CacheArgs) -> Result<ExitCode> {
    let n = drivestack_scene::dataset::Dataset::open(&a.dataset)?.len(None);
    let bar = if a.json { indicatif::ProgressBar::hidden() } else { super::score::progress_bar(n as u64, "caching") };
    let t = std::time::Instant::now();
    let summary = cache_dataset(&a.dataset, &a.out, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    let rate = if secs > 0.0 { summary.built as f64 / secs } else { 0.0 };
    for f in &summary.failures {
        eprintln!("{}: {}", f.token, f.error);
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "built": summary.built, "skipped": summary.skipped, "failed": summary.failed(),
                "seconds": secs, "scenes_per_second": rate,
            })
        );
    } else {
        println!(
            "metric caches in {}: {} built, {} unchanged, {} failed ({:.1} scenes/s)",
            a.out.display(),
            summary.built,
            summary.skipped,
            summary.failed(),
            rate
        );
    }
    if !summary.failures.is_empty() {
        bail!("{} of {} scenes could not be cached", summary.failed(), n);
    }
    Ok(ExitCode::SUCCESS)
}
