//! `drivestack dataset check|stats`.

use anyhow::{Context, Result};
use drivestack_scene::dataset;
use std::path::Path;
use std::process::ExitCode;

/// Prints every problem of the dataset; fails when there is any.
pub fn check(dir: &Path, json: bool) -> Result<ExitCode> {
    if !dir.is_dir() {
        anyhow::bail!("{}: not a directory (expected a dataset written by `drivestack generate`)", dir.display());
    }
    let report = dataset::check(dir);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{report}");
    }
    Ok(if report.is_ok() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Prints the dataset's statistics.
pub fn stats(dir: &Path, json: bool) -> Result<ExitCode> {
    let s = dataset::stats(dir).with_context(|| format!("reading the dataset in {}", dir.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!("{s}");
    }
    Ok(ExitCode::SUCCESS)
}
