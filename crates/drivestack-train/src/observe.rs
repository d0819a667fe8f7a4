//! The policy's doors: what the actor sees of a dataset scene, and how its action tokens become a trajectory.
//!
//! An observation holds the current frame's sensors only (and the ego history the prompt writes), never the
//! scene's future: the front camera as a photo (and, for the paired pass of §3.3, its rasterized teacher
//! render), the BEV cameras with the calibrations fitted to their image size, the driving command and the ego
//! state. Images are drawn in memory with the styles and seeds the dataset writer uses for the same frame
//! (`drivestack_world::dataset::{frame_scene, photo_seed, log_weather}`), at the sizes the actor's
//! configuration asks for, and kept as u8 CHW images so that a 16-log world fits in memory.
//!
//! Partial: images stored in a dataset (`generate --images …`, `navsim import`) are not read from disk yet;
//! every observation is rendered from the scene's current frame and map, the same pictures `generate` writes
//! for a synthetic world (at the actor's sizes rather than the dataset's).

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

/// Draws the observation of `scene`'s current frame for `spec` (photo look `weather`). Reuses `renderer`'s
/// buffers.
pub fn observe(
    scene: &Scene,
    map: &Map,
    spec: &ObservationSpec,
    weather: Option<Weather>,
    renderer: &mut CameraRenderer,
) -> Result<Observation> {
    let current = frame_scene(scene, scene.current_frame());
    let seed = photo_seed(&current.token);
    let camera = |n: CameraName| -> Result<Camera> {
        scene.camera(n).cloned().ok_or_else(|| {
            TrainError::Input(format!("scene {}: no calibration for camera {n:?}, which the actor reads", scene.token))
        })
    };
    let photo = CameraStyle::Photo(PhotoStyle { weather, ..PhotoStyle::default() });
    let mut out = Vec::new();
    let front = camera(CameraName::F0)?;
    renderer.render(&current, map, std::slice::from_ref(&front), &photo, spec.front_size, seed, &mut out);
    let front_img = ChwImage::from_rgb(out.first().ok_or_else(|| TrainError::Input("no front image drawn".into()))?);
    let raster_front = if spec.paired {
        renderer.render(
            &current,
            map,
            std::slice::from_ref(&front),
            &CameraStyle::teacher(),
            spec.front_size,
            seed,
            &mut out,
        );
        Some(ChwImage::from_rgb(out.first().ok_or_else(|| TrainError::Input("no teacher image drawn".into()))?))
    } else {
        None
    };
    let bev_cams = spec.bev_cameras.iter().map(|&n| camera(n)).collect::<Result<Vec<_>>>()?;
    let (bw, bh) = spec.bev_size;
    let bev_images = if bev_cams.is_empty() {
        Vec::new()
    } else {
        renderer.render(&current, map, &bev_cams, &photo, spec.bev_size, seed, &mut out);
        out.iter().map(ChwImage::from_rgb).collect()
    };
    Ok(Observation {
        command: scene.current_frame().ego.driving_command,
        ego: EgoState::from_scene(scene),
        front: front_img,
        raster_front,
        bev_images,
        bev_calibrations: bev_cams.iter().map(|c| c.fitted(bw, bh)).collect(),
        previous_bev: None,
    })
}

/// The trajectory of an action tail (2S ids, an end id after them is ignored), through the action tokenizer.
pub fn trajectory_of(tokenizer: &ActionTokenizer, ids: &[u32]) -> Result<Trajectory> {
    let n = drivestack_tokenizer::TOKENS_PER_TRAJECTORY;
    let tail = &ids[..ids.len().min(n)];
    tokenizer.decode(tail).map_err(|e| TrainError::Input(format!("action tokens {tail:?}: {e}")))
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
