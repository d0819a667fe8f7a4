//! `drivestack render camera` (teacher, photo or BEV-raster pictures of one scene) and `drivestack bench render`.

use crate::bench::{median, time_runs, Measurement};
use crate::cli::{BenchRenderArgs, CameraRenderStyle, RenderCameraArgs};
use crate::commands::render::load_scene_and_map;
use anyhow::{bail, Context, Result};
use drivestack_raster::bev_raster::{BevRaster, BevRasterConfig};
use drivestack_raster::synthetic::dense_scene;
use drivestack_raster::{render_camera, save_png, CameraRenderer, CameraStyle, RAP_SIZE};
use drivestack_scene::dataset::Dataset;
use drivestack_scene::{navsim_rig, CameraName};
use std::process::ExitCode;

/// Draws one camera (or the BEV raster) of one scene to a PNG.
pub fn camera(args: &RenderCameraArgs) -> Result<ExitCode> {
    let ds = Dataset::open(&args.dataset)?;
    let (scene, map) = load_scene_and_map(&ds, &args.scene)?;
    let image = match args.style {
        CameraRenderStyle::BevRaster => {
            let cfg = BevRasterConfig::default();
            BevRaster::render(&scene, &map, &cfg).to_image()
        }
        style => {
            let Some(name) = CameraName::parse(&args.camera) else {
                bail!(
                    "--camera {}: expected one of CAM_F0, CAM_L0, CAM_L1, CAM_L2, CAM_R0, CAM_R1, CAM_R2, CAM_B0",
                    args.camera
                )
            };
            let camera = match scene.camera(name) {
                Some(c) => c.clone(),
                None => navsim_rig().into_iter().find(|c| c.name == name).context("camera missing from the rig")?,
            };
            let (w, h) = (args.width.unwrap_or(RAP_SIZE.0), args.height.unwrap_or(RAP_SIZE.1));
            if !(16..=8192).contains(&w) || !(16..=8192).contains(&h) {
                bail!("--width {w} --height {h}: expected 16 to 8192 pixels each");
            }
            let style = if style == CameraRenderStyle::Teacher { CameraStyle::teacher() } else { CameraStyle::photo() };
            render_camera(&scene, &map, &camera, &style, (w, h), args.seed)
        }
    };
    save_png(&args.out, &image).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// `bench render`: milliseconds per frame of the teacher render of CAM_F0, CAM_L0 and CAM_R0 at 1920 × 1120 on
/// the dense synthetic scene (RAP's timing workload), with reused buffers, on all cores.
pub fn bench(args: &BenchRenderArgs) -> Result<ExitCode> {
    if args.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let (scene, map) = dense_scene();
    let cams: Vec<_> =
        [CameraName::F0, CameraName::L0, CameraName::R0].iter().filter_map(|&n| scene.camera(n).cloned()).collect();
    let style = CameraStyle::teacher();
    let mut renderer = CameraRenderer::default();
    let mut images = Vec::new();
    let times = time_runs(3, args.runs, || -> Result<()> {
        renderer.render(&scene, &map, &cams, &style, RAP_SIZE, 0, &mut images);
        Ok(())
    })?;
    let ms: Vec<f64> = times.iter().map(|t| t * 1e3).collect();
    let drawn = images.iter().map(|i| i.pixels().filter(|p| p.0 != [0, 0, 0]).count()).sum::<usize>();
    let fresh = time_runs(1, 3.min(args.runs), || -> Result<()> {
        let mut out = Vec::new();
        CameraRenderer::default().render(&scene, &map, &cams, &style, RAP_SIZE, 0, &mut out);
        Ok(())
    })?;
    Measurement::from_values("render_teacher_3cam_1920x1120", "ms", &ms)
        .with("cameras", cams.len())
        .with("lanes", map.layers.lanes.len())
        .with("boxes", scene.current_frame().agents.len())
        .with("lights", scene.current_frame().traffic_lights.len())
        .with("crosswalks", map.layers.crosswalks.len())
        .with("drawn_pixels", drawn)
        .with("threads", rayon::current_num_threads())
        .with("ms_with_fresh_buffers", median(&fresh) * 1e3)
        .with("speedup_vs_rap_470ms", 470.0 / median(&ms))
        .print(args.json);
    Ok(ExitCode::SUCCESS)
}
