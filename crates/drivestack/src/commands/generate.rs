//! `drivestack generate`: a synthetic world written as a dataset.

use crate::cli::GenerateArgs;
use anyhow::{bail, Context, Result};
use drivestack_scene::dataset::{DatasetWriter, Manifest};
use drivestack_world::{generate_world, summarize, World, WorldConfig};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Name of the resolved configuration written next to a generated dataset.
pub const RESOLVED_CONFIG: &str = "world.toml";

/// Reads a world config file, or the defaults.
pub fn load_config(path: Option<&PathBuf>) -> Result<WorldConfig> {
    match path {
        None => Ok(WorldConfig::default()),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading the world config {}", p.display()))?;
            WorldConfig::from_toml(&text).with_context(|| format!("{}", p.display()))
        }
    }
}

/// Simulates the world with a progress bar on stderr.
pub fn simulate(cfg: &WorldConfig, seed: u64, logs: usize, show_progress: bool) -> Result<World> {
    if logs == 0 {
        bail!("--logs 0: expected at least one log");
    }
    let bar = if show_progress { ProgressBar::new(logs as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{prefix:>10} [{bar:40}] {pos}/{len} logs {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("simulating");
    let world = generate_world(cfg, seed, logs, |n| bar.set_position(n as u64))?;
    bar.finish_and_clear();
    Ok(world)
}

/// Writes a simulated world as a dataset (maps once, scenes by split) plus the resolved config.
pub fn write_world(world: &World, cfg: &WorldConfig, seed: u64, dir: &Path, overwrite: bool) -> Result<Manifest> {
    let generator = serde_json::json!({
        "generator": "drivestack-world",
        "version": env!("CARGO_PKG_VERSION"),
        "logs": world.logs.len(),
        "seed": seed,
        "config": cfg,
    });
    let writer = DatasetWriter::create(dir, generator, Some(seed), overwrite)?;
    world.maps.par_iter().try_for_each(|m| writer.write_map(m))?;
    let split_of = |log: &str| -> &'static str {
        if world.splits.test.iter().any(|l| l == log) {
            "test"
        } else if world.splits.val.iter().any(|l| l == log) {
            "val"
        } else {
            "train"
        }
    };
    world.logs.par_iter().try_for_each(|log| {
        let split = split_of(&log.log_name);
        log.scenes.iter().try_for_each(|s| writer.write_scene(split, s))
    })?;
    let manifest = writer.finish()?;
    write_atomic(&dir.join(RESOLVED_CONFIG), cfg.to_toml().as_bytes())?;
    Ok(manifest)
}

/// Writes a small file atomically (temporary name, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes).with_context(|| format!("writing {}", tmp.display()))?;
    f.sync_all().with_context(|| format!("syncing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

pub fn run(args: &GenerateArgs) -> Result<ExitCode> {
    let cfg = load_config(args.config.as_ref())?;
    let t = std::time::Instant::now();
    let world = simulate(&cfg, args.seed, args.logs, !args.json)?;
    let manifest = write_world(&world, &cfg, args.seed, &args.out, args.force)?;
    let stats = summarize(world.scenes());
    let violations = world.violations();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "out": args.out,
                "logs": manifest.counts.logs,
                "scenes": manifest.counts.scenes,
                "seconds": t.elapsed().as_secs_f64(),
                "stats": stats,
                "violations": violations,
            }))?
        );
    } else {
        println!(
            "wrote {} logs, {} scenes, {} maps to {} in {:.1} s",
            manifest.counts.logs,
            manifest.counts.scenes,
            manifest.maps.len(),
            args.out.display(),
            t.elapsed().as_secs_f64()
        );
        println!("{stats}");
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The documented config file must stay equal to the built-in defaults.
    #[test]
    fn shipped_config_is_the_default() {
        let text = include_str!("../../../../configs/world.toml");
        let cfg = WorldConfig::from_toml(text).expect("configs/world.toml parses");
        assert_eq!(cfg, WorldConfig::default(), "configs/world.toml differs from WorldConfig::default()");
    }
}
