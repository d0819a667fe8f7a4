//! `drivestack render bev`.

use crate::cli::RenderBevArgs;
use anyhow::{bail, Context, Result};
use drivestack_raster::{render_scene_bev, save_png, BevExtent, BevPlotOptions};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::Map;
use std::process::ExitCode;

/// Draws one scene of a dataset to a PNG.
pub fn bev(args: &RenderBevArgs) -> Result<ExitCode> {
    if !(args.range > 0.0 && args.range <= 500.0) {
        bail!("--range {}: expected a half-width in metres in (0, 500]", args.range);
    }
    if !(args.resolution >= 0.01 && args.resolution <= 10.0) {
        bail!("--resolution {}: expected metres per pixel in [0.01, 10]", args.resolution);
    }
    if args.range / args.resolution > 8000.0 {
        bail!("--range / --resolution gives more than 16000 pixels across; use a coarser --resolution");
    }
    let ds = Dataset::open(&args.dataset)?;
    let (scene, map) = load_scene_and_map(&ds, &args.scene)?;
    let opts = BevPlotOptions {
        extent: BevExtent::square(args.range),
        metres_per_pixel: args.resolution,
        ..BevPlotOptions::default()
    };
    let image = render_scene_bev(&scene, &map, &opts);
    save_png(&args.out, &image).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// A scene and its map, with errors that say which token or map is missing.
pub fn load_scene_and_map(ds: &Dataset, token: &str) -> Result<(drivestack_scene::Scene, Map)> {
    if ds.log_of(token).is_none() {
        bail!(
            "scene `{token}` is not in the dataset {} (its manifest lists {} scenes; see `drivestack dataset stats`)",
            ds.dir().display(),
            ds.len(None)
        );
    }
    let scene = ds.scene(token)?;
    let layers = ds.load_map(&scene.map_name)?;
    Ok((scene, Map::new(layers)))
}
