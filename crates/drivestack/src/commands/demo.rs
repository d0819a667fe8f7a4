//! `drivestack demo`: the whole pipeline on the embedded default. Its world stage lives here: generate a
//! synthetic world, check it, print its statistics, write the benchmark card of its test split (expert,
//! constant-velocity, PDM-Closed and ego-knn plans scored with EPDMS), and draw a few scenes (bird's-eye views,
//! one per situation where possible, and the front camera as teacher render and photo). The training stages,
//! the evaluation and the report are in [`crate::commands::pipeline`].

use crate::cli::DemoArgs;
use crate::commands::generate::simulate;
use crate::commands::score::progress_bar;
use anyhow::{bail, Context, Result};
use drivestack_pdm::baselines::EgoKnn;
use drivestack_pdm::benchmark::{BenchmarkCard, BenchmarkError, BenchmarkInputs};
use drivestack_pdm::V2Options;
use drivestack_raster::{grid, render_camera, render_scene_bev, save_png, BevPlotOptions, CameraStyle, PhotoStyle};
use drivestack_scene::dataset::{self, atomic_write, Dataset};
use drivestack_scene::CameraName;
use drivestack_scene::{Map, Scene, Situation};
use drivestack_world::dataset::{log_weather, photo_seed};
use drivestack_world::{summarize, write_world, WorldConfig};
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// Picks up to `n` scenes that together show as many situations as possible, then fills up with scenes spread
/// over the world.
fn pick_scenes<'a>(scenes: &[&'a Scene], n: usize) -> Vec<(&'a Scene, Option<Situation>)> {
    let mut picked: Vec<(&Scene, Option<Situation>)> = Vec::new();
    let mut used = BTreeSet::new();
    for sit in Situation::ALL {
        if picked.len() >= n {
            break;
        }
        if let Some(s) = scenes.iter().find(|s| s.situations.contains(&sit) && !used.contains(&s.token)) {
            used.insert(s.token.clone());
            picked.push((s, Some(sit)));
        }
    }
    let mut i = 0;
    while picked.len() < n && i < scenes.len() {
        let s = scenes[(i * 7919) % scenes.len()];
        if used.insert(s.token.clone()) {
            picked.push((s, None));
        }
        i += 1;
    }
    picked
}

/// What the world stage leaves for the report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WorldOutputs {
    /// Scene pictures written (file names in the demo directory) with their labels.
    pub pictures: Vec<(String, String)>,
    /// Logs, scenes and maps of the dataset.
    pub counts: (usize, usize, usize),
    /// Scenes of the test split.
    pub test_scenes: usize,
}

/// `drivestack demo`: with the model built in, the whole pipeline (world, three stages, evaluation, report);
/// without it, the world stage alone.
pub fn run(args: &DemoArgs) -> Result<std::process::ExitCode> {
    if args.logs == 0 {
        bail!("--logs 0: the demo needs at least one log");
    }
    if !(args.minutes.is_finite() && args.minutes > 0.0) {
        bail!("--minutes {}: expected a positive number of minutes", args.minutes);
    }
    #[cfg(feature = "model")]
    crate::commands::pipeline::run(args)?;
    #[cfg(not(feature = "model"))]
    {
        if args.force {
            remove_demo_dir(&args.out)?;
        }
        world_stage(args, &args.out)?;
        println!(
            "(built without the model: the training stages — preset `{}`{} — need the default `model` feature)",
            args.preset,
            args.steps.map_or_else(String::new, |n| format!(", {n} steps each"))
        );
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The world stage: generate, check, statistics, benchmark card of the test split, scene pictures; everything
/// under `out`, the dataset in `out/dataset`.
/// Removes `dir` for `--force`, only when it is a demo's directory (a `pipeline.json`, or a demo dataset) or
/// empty: `--out` naming another directory is refused rather than emptied.
pub fn remove_demo_dir(dir: &std::path::Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let empty = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.next().is_none();
    let demo = dir.join("pipeline.json").is_file() || dir.join("dataset/manifest.json").is_file();
    if !(empty || demo) {
        bail!("--force: {} is not a demo directory (no pipeline.json, no dataset/); not removing it", dir.display());
    }
    std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))
}

pub fn world_stage(args: &DemoArgs, out: &std::path::Path) -> Result<WorldOutputs> {
    let cfg = WorldConfig::default();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data_dir = out.join("dataset");
    let t0 = std::time::Instant::now();

    println!("      generating a synthetic world: {} logs, seed {}", args.logs, args.seed);
    let mut world = simulate(&cfg, args.seed, args.logs, true)?;
    let filter = drivestack_world::apply_filter(&mut world, &cfg, args.seed);
    for (split, c) in &filter.splits {
        println!("      filter {split}: kept {} of {} scenes", c.kept, c.before);
    }
    let manifest = write_world(&world, &cfg, args.seed, &data_dir, true)?;
    println!(
        "      {} logs, {} scenes, {} maps -> {} ({:.1} s)",
        manifest.counts.logs,
        manifest.counts.scenes,
        manifest.maps.len(),
        data_dir.display(),
        t0.elapsed().as_secs_f64()
    );

    println!("      checking the dataset");
    let report = dataset::check(&data_dir);
    println!("      {}", report.to_string().lines().last().unwrap_or_default());
    if !report.is_ok() {
        println!("{report}");
        bail!("the generated dataset in {} has problems (listed above)", data_dir.display());
    }

    println!("      statistics");
    let stats = dataset::stats(&data_dir)?;
    let world_stats = summarize(world.scenes());
    let violations = world.violations();
    let stats_text = format!("{stats}\n\n{world_stats}\n\nsimulation safety counters (10 Hz): {violations:?}\n");
    println!("{stats_text}");
    atomic_write(&out.join("stats.txt"), stats_text.as_bytes())?;

    println!("      benchmark card of the test split (EPDMS, NAVSIM v2; ego-knn fitted on the train split)");
    let card = match BenchmarkInputs::load(&Dataset::open(&data_dir)?, "test") {
        Ok(inputs) => {
            let bar = progress_bar(inputs.progress_steps(), "      scoring");
            let card = BenchmarkCard::run(&inputs, EgoKnn::DEFAULT_K, V2Options::default(), &|| bar.inc(1))?;
            bar.finish_and_clear();
            Some(card)
        }
        Err(BenchmarkError::EmptySplit { .. }) => {
            println!("      the test split has no scenes (too few logs): no benchmark card");
            None
        }
        Err(e) => return Err(e.into()),
    };
    if let Some(card) = &card {
        for line in card.to_markdown().lines() {
            println!("      {line}");
        }
        let [json_path, md_path] = card.write(out)?;
        println!("      benchmark card: {} and {}", md_path.display(), json_path.display());
    }

    println!("      drawing scenes");
    let maps: Vec<Map> = world.maps.iter().cloned().map(Map::new).collect();
    let map_of = |name: &str| maps.iter().find(|m| m.layers.name == name);
    let scenes: Vec<&Scene> = world.scenes().collect();
    let mut images = Vec::new();
    let mut pictures = Vec::new();
    let mut report_md = String::new();
    let _ = writeln!(report_md, "# DriveStack demo\n");
    let _ = writeln!(
        report_md,
        "{} logs, {} scenes on {} maps, seed {}; dataset check: {} problems.\n",
        manifest.counts.logs,
        manifest.counts.scenes,
        manifest.maps.len(),
        args.seed,
        report.problems.len()
    );
    let _ = writeln!(report_md, "```\n{stats_text}```\n");
    if let Some(card) = &card {
        // The card one heading level down, under the report's title.
        for line in card.to_markdown().lines() {
            let sub = if line.starts_with('#') { "#" } else { "" };
            let _ = writeln!(report_md, "{sub}{line}");
        }
        let _ = writeln!(report_md, "\n(also in `benchmark.md` and `benchmark.json`)\n");
    }
    let opts = BevPlotOptions::default();
    for (scene, sit) in pick_scenes(&scenes, args.pictures) {
        let Some(map) = map_of(&scene.map_name) else {
            bail!("scene {} refers to map {} which the world does not hold", scene.token, scene.map_name);
        };
        let image = render_scene_bev(scene, map, &opts);
        let label = sit.map(|s| s.name()).unwrap_or("scene");
        let name = format!("bev_{label}_{}.png", scene.token);
        let file = out.join(&name);
        save_png(&file, &image)?;
        pictures.push((name, format!("{label}: scene {}", scene.token)));
        println!("      {}", file.display());
        let _ = writeln!(report_md, "![{label}]({})\n", file.file_name().and_then(|f| f.to_str()).unwrap_or_default());
        images.push(image);
    }
    // The first scene's front camera, as the teacher render (what Render-Teacher Alignment uses) and as the
    // photo-style image the model sees, with the weather and noise seed the dataset writer gives that frame.
    if let Some(scene) = scenes.first() {
        if let (Some(map), Some(cam)) = (map_of(&scene.map_name), scene.camera(CameraName::F0)) {
            let size = (640, 373);
            let teacher = render_camera(scene, map, cam, &CameraStyle::Teacher(Default::default()), size, 0);
            let style = CameraStyle::Photo(PhotoStyle {
                weather: Some(log_weather(args.seed, &scene.log_name)),
                ..PhotoStyle::default()
            });
            let photo = render_camera(scene, map, cam, &style, size, photo_seed(&scene.current_frame().token));
            let file = out.join("teacher_vs_photo.png");
            save_png(&file, &grid(&[teacher, photo], 2, 8))?;
            pictures.push(("teacher_vs_photo.png".into(), "front camera: teacher render and photo style".into()));
            println!("      {}", file.display());
            let _ = writeln!(
                report_md,
                "Front camera, teacher render and photo style:\n\n![teacher vs photo](teacher_vs_photo.png)\n"
            );
        }
    }
    if !images.is_empty() {
        let sheet = grid(&images, 2, 8);
        let file = out.join("overview.png");
        save_png(&file, &sheet)?;
        println!("      {}", file.display());
    }
    atomic_write(&out.join("world.md"), report_md.as_bytes())?;
    println!("      world done in {:.1} s ({})", t0.elapsed().as_secs_f64(), out.join("world.md").display());
    let test_scenes = card.as_ref().map_or(0, |c| c.scenes);
    Ok(WorldOutputs {
        pictures,
        counts: (manifest.counts.logs, manifest.counts.scenes, manifest.maps.len()),
        test_scenes,
    })
}
