//! `drivestack generate`: a synthetic world written as a dataset, with photo-style sensor images and teacher
//! renders per frame (`drivestack_world::dataset`: file layout, update in place).
//!
//! Re-running on an existing dataset (without `--force`) updates it in place: maps and scenes are rewritten,
//! images that still match the previous manifest are kept, missing or corrupt ones are rendered again.

use crate::cli::GenerateArgs;
use anyhow::{bail, Context, Result};
use drivestack_scene::CameraName;
use drivestack_world::dataset::{self, ImageOptions, WriteMode};
use drivestack_world::{apply_filter, generate_world, summarize, write_world_with, World, WorldConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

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

/// A progress bar on stderr (hidden unless `show`): `prefix [bar] pos/len unit elapsed eta`.
pub fn progress_bar(show: bool, prefix: &'static str, unit: &str) -> ProgressBar {
    let bar = if show { ProgressBar::new(0) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{prefix:>10}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{elapsed_precise}} eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix);
    bar
}

/// Simulates the world with a progress bar on stderr.
pub fn simulate(cfg: &WorldConfig, seed: u64, logs: usize, show_progress: bool) -> Result<World> {
    if logs == 0 {
        bail!("--logs 0: expected at least one log");
    }
    let bar = progress_bar(show_progress, "simulating", "logs");
    bar.set_length(logs as u64);
    let world = generate_world(cfg, seed, logs, |n| bar.set_position(n as u64))?;
    bar.finish_and_clear();
    Ok(world)
}

/// Which images `generate` writes (`--images`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageSet {
    None,
    Photo,
    Teacher,
    All,
}

impl From<ImageSet> for dataset::ImageSet {
    fn from(s: ImageSet) -> Self {
        match s {
            ImageSet::None => dataset::ImageSet::None,
            ImageSet::Photo => dataset::ImageSet::Photo,
            ImageSet::Teacher => dataset::ImageSet::Teacher,
            ImageSet::All => dataset::ImageSet::All,
        }
    }
}

/// The file format of photo-style sensor images (`--photo-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PhotoFormat {
    /// JPEG at quality 90, as NAVSIM's sensor blobs: about 10× smaller than PNG on the photo style's noise.
    Jpg,
    /// Lossless PNG.
    Png,
}

impl From<PhotoFormat> for dataset::PhotoFormat {
    fn from(f: PhotoFormat) -> Self {
        match f {
            PhotoFormat::Jpg => dataset::PhotoFormat::Jpg,
            PhotoFormat::Png => dataset::PhotoFormat::Png,
        }
    }
}

/// The image options of the command line (`--images`, `--cameras`, `--teacher-cameras`, sizes, format).
pub fn image_options(args: &GenerateArgs) -> ImageOptions {
    ImageOptions::select(
        args.images.into(),
        &args.cameras,
        args.photo_size,
        args.photo_format.into(),
        &args.teacher_cameras,
        args.teacher_size,
    )
}

/// Parses `WIDTHxHEIGHT` (both in 16 ..= 8192).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 480x270"))?;
    let parse = |v: &str| -> Result<u32, String> {
        let n: u32 = v.trim().parse().map_err(|_| format!("{s:?}: {v:?} is not a whole number"))?;
        if (16..=8192).contains(&n) {
            Ok(n)
        } else {
            Err(format!("{s:?}: {n} is outside 16 ..= 8192"))
        }
    };
    Ok((parse(w)?, parse(h)?))
}

/// Parses a camera name (`CAM_F0`, case-insensitive).
pub fn parse_camera(s: &str) -> Result<CameraName, String> {
    CameraName::parse(s.trim()).ok_or_else(|| {
        let all: Vec<&str> = CameraName::ALL.iter().map(|c| c.as_str()).collect();
        format!("{s:?} is not a camera; expected one of {}", all.join(", "))
    })
}

pub fn run(args: &GenerateArgs) -> Result<ExitCode> {
    let cfg = load_config(args.config.as_ref())?;
    let images = image_options(args);
    let mode = if args.force { WriteMode::Create { overwrite: true } } else { WriteMode::Update };
    let t = std::time::Instant::now();
    let mut world = simulate(&cfg, args.seed, args.logs, !args.json)?;
    let filter = apply_filter(&mut world, &cfg, args.seed);
    if !args.json {
        for (split, c) in &filter.splits {
            eprintln!(
                "filter {split}: kept {} of {} scenes (dropped: {} constant velocity {} ≥ {}, {} expert label errors, {} stationary, {} unscorable)",
                c.kept,
                c.before,
                c.dropped_constant_velocity,
                match cfg.filter.metric {
                    drivestack_world::FilterMetric::Pdms => "PDMS",
                    drivestack_world::FilterMetric::Epdms => "EPDMS",
                },
                cfg.filter.cv_pdms_max,
                c.dropped_label_error,
                c.dropped_stationary,
                c.dropped_unscorable
            );
        }
    }
    let t_images = std::time::Instant::now();
    let bar = progress_bar(!args.json, "images", "frames");
    let (manifest, counts) = write_world_with(&world, &cfg, args.seed, &args.out, mode, &images, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let write_s = t_images.elapsed().as_secs_f64();
    let stats = summarize(world.scenes());
    let violations = world.violations();
    let events = world.events();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "out": args.out,
                "logs": manifest.counts.logs,
                "scenes": manifest.counts.scenes,
                "images": counts,
                "write_seconds": write_s,
                "seconds": t.elapsed().as_secs_f64(),
                "stats": stats,
                "violations": violations,
                "events": events,
                "filter": filter,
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
        println!(
            "expert safety counters: {} ego collisions, {} steps off the drivable area, {} red-light entries; {} collisions between other agents",
            violations.ego_collisions, violations.ego_off_drivable, violations.ego_red_light_entries, violations.agent_collisions
        );
        println!(
            "staged events: {} blocked lanes, {} cyclists, {} lead vehicles braking, {} cut-ins, {} pedestrian step-outs",
            events.blocked_lane, events.cyclist, events.lead_braking, events.cut_in, events.pedestrian_step_out
        );
        if !images.is_none() {
            let rate = if write_s > 0.0 { counts.written as f64 / write_s } else { 0.0 };
            println!(
                "images of {} frames: {} written ({rate:.1} images/s), {} reused",
                counts.frames, counts.written, counts.reused
            );
        }
        println!("{stats}");
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The command line's defaults are the documented ones, and the flags map onto the options.
    #[test]
    fn command_line_defaults_and_flags() {
        use clap::Parser;
        let parse = |extra: &[&str]| -> GenerateArgs {
            let argv = ["drivestack", "generate", "--out", "d"].iter().chain(extra).copied();
            match crate::cli::Cli::try_parse_from(argv).expect("parses").command {
                crate::cli::Command::Generate(a) => a,
                other => panic!("not generate: {other:?}"),
            }
        };
        assert_eq!(image_options(&parse(&[])), ImageOptions::default_images());
        let a = parse(&["--images", "photo", "--cameras", "CAM_R0,cam_f0,CAM_R0", "--photo-size", "320x180"]);
        let o = image_options(&a);
        assert_eq!(o.photo_cameras, vec![CameraName::F0, CameraName::R0]);
        assert_eq!(o.photo_size, (320, 180));
        assert!(o.teacher_cameras.is_empty());
        assert!(image_options(&parse(&["--images", "none"])).is_none());
        let t = image_options(&parse(&["--images", "teacher", "--teacher-size", "256x150"]));
        assert_eq!(
            (t.photo_cameras.len(), t.teacher_cameras.clone(), t.teacher_size),
            (0, vec![CameraName::F0], (256, 150))
        );
    }

    #[test]
    fn sizes_and_cameras_parse() {
        assert_eq!(parse_size("480x270"), Ok((480, 270)));
        assert_eq!(parse_size("512X300"), Ok((512, 300)));
        assert!(parse_size("480").is_err());
        assert!(parse_size("0x10").is_err());
        assert!(parse_size("axb").is_err());
        assert_eq!(parse_camera("cam_l0"), Ok(CameraName::L0));
        assert!(parse_camera("CAM_X9").is_err());
    }
}
