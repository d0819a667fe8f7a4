//! The policy's doors: what the actor sees of a dataset scene, and how its action tokens become a trajectory.
//!
//! An observation holds the current frame's sensors only (and the ego history the prompt writes), never the
//! scene's future: the front camera as a photo (and, for the paired pass of §3.3, its teacher render), the BEV
//! cameras with their calibrations for the image size, the driving command and the ego state. Images are kept
//! as u8 CHW images at the sizes the actor's configuration asks for, so that a 16-log world fits in memory.
//!
//! Where the dataset holds a frame's images (`generate --images …`, `navsim import`), they are read and resized
//! to the actor's sizes (the calibration resized with them); a listed image that cannot be read is an error
//! naming the file. Where it does not, they are drawn in memory from the frame and its map with the styles and
//! seeds the dataset writer uses for that frame (`drivestack_world::dataset::{frame_scene, photo_seed,
//! log_weather}`), so that a world generated without images trains on the pictures `generate` would write.

use std::path::Path;

use drivestack_model::actor::{ActorConfig, ChwImage, EgoState, Observation};
use drivestack_raster::{CameraRenderer, CameraStyle, PhotoStyle, Weather};
use drivestack_scene::trajectory::TRAJECTORY_POSES;
use drivestack_scene::{Camera, CameraName, Map, Scene, Trajectory};
use drivestack_tokenizer::ActionTokenizer;
use drivestack_world::dataset::{frame_scene, log_weather, photo_seed};

use crate::error::{Result, TrainError};

/// What to draw for an actor: derived from its configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationSpec {
    /// Front image `(width, height)`.
    pub front_size: (u32, u32),
    /// The BEV encoder's cameras, in order.
    pub bev_cameras: Vec<CameraName>,
    /// Their image size (empty camera list: no BEV images).
    pub bev_size: (u32, u32),
    /// Whether to draw the front camera's teacher render too (the paired pass).
    pub paired: bool,
}

impl ObservationSpec {
    /// The spec of an actor configuration; `paired` adds the teacher render of the front camera.
    pub fn of(config: &ActorConfig, paired: bool) -> Self {
        let with_bev = config.mode.has_bev_tokens();
        ObservationSpec {
            front_size: config.front_size,
            bev_cameras: if with_bev { config.bev_cameras.clone() } else { Vec::new() },
            bev_size: config.bev.image_size,
            paired,
        }
    }
}

/// The photo look of a log: the world's per-log weather when the dataset was generated with a seed, the
/// default look otherwise.
pub fn weather_of(world_seed: Option<u64>, log_name: &str) -> Option<Weather> {
    world_seed.map(|s| log_weather(s, log_name))
}

/// Where a frame's stored images are read from: the dataset's root directory.
#[derive(Debug, Clone, Copy)]
pub struct ImageRoot<'a>(pub &'a Path);

/// Reads a stored image and resizes it to `size`: the image and the calibration for it (`camera` is the
/// native calibration; the stored image was drawn or taken at its own size, so the calibration is first fitted
/// to that size, then resized with the image).
fn stored_image(path: &Path, camera: &Camera, size: (u32, u32)) -> Result<(ChwImage, Camera)> {
    let img = image::open(path).map_err(|e| TrainError::file(path, format!("not a readable image: {e}")))?.to_rgb8();
    let (w, h) = img.dimensions();
    let at_size = camera.fitted(w, h);
    let img = if (w, h) == size {
        img
    } else {
        image::imageops::resize(&img, size.0, size.1, image::imageops::FilterType::Triangle)
    };
    Ok((ChwImage::from_rgb(&img), at_size.resized(size.0, size.1)))
}

/// The observation of `scene`'s current frame for `spec` (photo look `weather` where images are drawn; stored
/// images are read under `root` where the frame lists them). Reuses `renderer`'s buffers.
pub fn observe(
    scene: &Scene,
    map: &Map,
    spec: &ObservationSpec,
    weather: Option<Weather>,
    root: Option<ImageRoot<'_>>,
    renderer: &mut CameraRenderer,
) -> Result<Observation> {
    let frame = scene.current_frame();
    let current = frame_scene(scene, frame);
    let seed = photo_seed(&current.token);
    let camera = |n: CameraName| -> Result<Camera> {
        scene.camera(n).cloned().ok_or_else(|| {
            TrainError::Input(format!("scene {}: no calibration for camera {n:?}, which the actor reads", scene.token))
        })
    };
    let photo = CameraStyle::Photo(PhotoStyle { weather, ..PhotoStyle::default() });
    let teacher = CameraStyle::teacher();
    let mut out = Vec::new();
    // One camera: the stored image when the frame lists one, else a render at `size` in `style`.
    let mut image_of =
        |cam: &Camera, stored: Option<&String>, style: &CameraStyle, size: (u32, u32)| -> Result<(ChwImage, Camera)> {
            if let (Some(ImageRoot(dir)), Some(rel)) = (root, stored) {
                return stored_image(&dir.join(rel), cam, size);
            }
            renderer.render(&current, map, std::slice::from_ref(cam), style, size, seed, &mut out);
            let img = out.first().ok_or_else(|| TrainError::Input(format!("no {:?} image drawn", cam.name)))?;
            Ok((ChwImage::from_rgb(img), cam.fitted(size.0, size.1)))
        };
    let front = camera(CameraName::F0)?;
    let (front_img, _) = image_of(&front, frame.images.get(&CameraName::F0), &photo, spec.front_size)?;
    let raster_front = if spec.paired {
        Some(image_of(&front, frame.teacher_images.get(&CameraName::F0), &teacher, spec.front_size)?.0)
    } else {
        None
    };
    let mut bev_images = Vec::with_capacity(spec.bev_cameras.len());
    let mut bev_calibrations = Vec::with_capacity(spec.bev_cameras.len());
    for &n in &spec.bev_cameras {
        let (img, cal) = image_of(&camera(n)?, frame.images.get(&n), &photo, spec.bev_size)?;
        bev_images.push(img);
        bev_calibrations.push(cal);
    }
    Ok(Observation {
        command: frame.ego.driving_command,
        ego: EgoState::from_scene(scene),
        front: front_img,
        raster_front,
        bev_images,
        bev_calibrations,
        previous_bev: None,
    })
}

/// The trajectory of an action tail (2S ids, an end id after them is ignored), through the action tokenizer.
pub fn trajectory_of(tokenizer: &ActionTokenizer, ids: &[u32]) -> Result<Trajectory> {
    let n = drivestack_tokenizer::TOKENS_PER_TRAJECTORY;
    let tail = &ids[..ids.len().min(n)];
    tokenizer.decode(tail).map_err(|e| TrainError::Input(format!("action tokens {tail:?}: {e}")))
}

/// The plan of an action tail in the scorer's form (ego-local `[x, y, heading]` per pose), see [`trajectory_of`].
pub fn plan_of(tokenizer: &ActionTokenizer, ids: &[u32]) -> Result<Vec<[f64; 3]>> {
    Ok(trajectory_of(tokenizer, ids)?.poses.into_iter().map(<[f64; 3]>::from).collect())
}

/// The expert's target ids of `scene`: its 2S action ids and the end id (the cross-entropy target), or `None`
/// when the scene has no full 8-pose future.
pub fn expert_target(tokenizer: &ActionTokenizer, scene: &Scene) -> Result<Option<Vec<u32>>> {
    let expert = scene.future_trajectory();
    if expert.poses.len() != TRAJECTORY_POSES {
        return Ok(None);
    }
    let ids = tokenizer.encode(&expert).map_err(|e| TrainError::Input(format!("scene {}: {e}", scene.token)))?;
    let mut target = ids.to_vec();
    target.push(tokenizer.vocabulary().end_id);
    Ok(Some(target))
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_model::actor::presets::preset;
    use drivestack_pdm::evaluate::SceneSet;
    use drivestack_scene::dataset::Dataset;
    use drivestack_world::dataset::{write_world_with, ImageOptions, PhotoFormat, WriteMode};
    use drivestack_world::{generate_world, WorldConfig};

    #[test]
    fn stored_images_are_read_and_a_missing_one_names_its_file() {
        let cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
        let world = generate_world(&cfg, 5, 2, |_| ()).expect("the small world simulates");
        let opts = ImageOptions {
            photo_cameras: vec![CameraName::L0, CameraName::F0, CameraName::R0],
            photo_size: (64, 36),
            photo_format: PhotoFormat::Png,
            teacher_cameras: vec![CameraName::F0],
            teacher_size: (64, 38),
        };
        let tmp = tempfile::tempdir().expect("temp dir");
        let dir = tmp.path().join("data");
        write_world_with(&world, &cfg, 5, &dir, WriteMode::Create { overwrite: false }, &opts, |_, _| ())
            .expect("writes");
        let ds = Dataset::open(&dir).expect("opens");
        let set = SceneSet::load(&ds, None).expect("loads");
        let scene = &set.scenes[0];
        let map = &set.maps[&scene.map_name];
        let config = preset("tiny").expect("tiny").config;
        let spec = ObservationSpec::of(&config, true);
        let mut r = CameraRenderer::default();
        let root = Some(ImageRoot(ds.dir()));
        let stored = observe(scene, map, &spec, None, root, &mut r).expect("reads the stored images");
        let drawn = observe(scene, map, &spec, None, None, &mut r).expect("draws");
        assert_eq!((stored.front.width, stored.front.height), (128, 64));
        assert_eq!(stored.bev_images.len(), 3);
        assert_eq!((stored.bev_images[0].width, stored.bev_images[0].height), (64, 32));
        // Upscaled 64 × 36 photos are not the 128 × 64 render: the stored file was used.
        assert_ne!(stored.front, drawn.front);
        // The calibration follows the stored image: fitted to 64 × 36, then resized to 64 × 32.
        let l0 = scene.camera(CameraName::L0).expect("L0");
        assert_eq!(stored.bev_calibrations[0], l0.fitted(64, 36).resized(64, 32));
        // A listed image that is gone is an error naming it, not a silent render.
        let rel = scene.current_frame().images[&CameraName::F0].clone();
        std::fs::remove_file(dir.join(&rel)).expect("deletes");
        let err = observe(scene, map, &spec, None, root, &mut r).expect_err("missing image");
        assert!(err.to_string().contains(&rel), "{err}");
    }
}
