//! NAVSIM logs + nuPlan maps + sensor blobs → a DriveStack dataset (`drivestack_scene::dataset` format): one
//! split named after the logs directory (e.g. `test`), the maps the scenes use stored once, the camera JPEGs of
//! every frame copied under `sensors/`.

use crate::error::{NavsimError, Result};
use crate::map::load_map;
use crate::scene::{load_scenes, SceneFilter};
use crate::sensors::LazyImage;
use drivestack_scene::dataset::{DatasetWriter, Manifest};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Where the inputs are.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// `navsim_logs/<split>/`.
    pub logs: PathBuf,
    /// nuPlan maps root (with `nuplan-maps-v1.0.json`).
    pub maps: PathBuf,
    /// `sensor_blobs/<split>/`; `None` imports no images.
    pub sensors: Option<PathBuf>,
    pub filter: SceneFilter,
    /// Split name in the dataset; default: the logs directory's name.
    pub split: Option<String>,
}

/// Imports the scenes selected by the filter into a new dataset at `out` (`overwrite` replaces a previous one).
/// A filter that selects no scene is an error raised before `out` is touched, so it never wipes a previous
/// dataset.
pub fn import_dataset(opts: &ImportOptions, out: &Path, overwrite: bool) -> Result<Manifest> {
    let scenes = load_scenes(&opts.logs, &opts.filter)?;
    if scenes.is_empty() {
        return Err(NavsimError::Log { path: opts.logs.clone(), message: "the scene filter selects no scene".into() });
    }
    let split = opts
        .split
        .clone()
        .or_else(|| opts.logs.file_name().and_then(|s| s.to_str()).map(String::from))
        .unwrap_or_else(|| "test".to_string());
    let generator = serde_json::json!({
        "generator": "drivestack-navsim import",
        "num_history_frames": opts.filter.num_history_frames,
        "num_future_frames": opts.filter.num_future_frames,
        "frame_interval": opts.filter.frame_interval,
        "has_route": opts.filter.has_route,
    });
    let writer = DatasetWriter::create(out, generator, None, overwrite)?;
    let mut maps_written = BTreeSet::new();
    let mut images: BTreeMap<(String, String, drivestack_scene::CameraName), String> = BTreeMap::new();
    for s in &scenes {
        if maps_written.insert(s.metadata.map_name.clone()) {
            writer.write_map(&load_map(&opts.maps, &s.metadata.map_name)?)?;
        }
        let sensor_root = opts.sensors.clone();
        let size = |rel: &str| -> Option<(u32, u32)> {
            sensor_root.as_ref().and_then(|r| LazyImage::new(r, rel).dimensions().ok())
        };
        let mut scene = s.to_scene(&size)?;
        if let Some(root) = &opts.sensors {
            for (frame, log_frame) in scene.frames.iter_mut().zip(&s.frames) {
                for (&cam, c) in &log_frame.cams {
                    let key = (s.metadata.log_name.clone(), log_frame.token.clone(), cam);
                    let rel = match images.get(&key) {
                        Some(r) => r.clone(),
                        None => {
                            let bytes = LazyImage::new(root, &c.data_path).bytes()?;
                            let r = writer.write_image(&s.metadata.log_name, cam, &log_frame.token, &bytes)?;
                            images.insert(key, r.clone());
                            r
                        }
                    };
                    frame.images.insert(cam, rel);
                }
            }
        }
        writer.write_scene(&split, &scene)?;
    }
    Ok(writer.finish()?)
}
