//! Training samples: a scene's observation (rendered once, u8 images), the expert's action ids and, for the
//! paired pass, the mask weights of the teacher image's camera tokens, and the BEV semantic target of `L_bev`.

use std::collections::BTreeMap;

use drivestack_model::actor::{ActorConfig, Observation};
use drivestack_raster::CameraRenderer;
use drivestack_scene::{DrivingCommand, Map, Scene, Situation};
use drivestack_tokenizer::ActionTokenizer;
use rayon::prelude::*;

use crate::error::{Result, TrainError};
use crate::losses::{mask_weights, teacher_token_means};
use crate::observe::{expert_target, observe, weather_of, ImageRoot, ObservationSpec};

/// One sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The scene token.
    pub token: String,
    /// What the actor sees (with the teacher front image when paired).
    pub obs: Observation,
    /// The 2S expert ids followed by the end id.
    pub target: Vec<u32>,
    /// `w_k` of the teacher image's camera tokens (paired samples; empty otherwise).
    pub mask_weights: Vec<f32>,
    /// The `L_bev` target ([`crate::bev_target`]; empty when the actor has no BEV semantic head).
    pub bev_target: Vec<u8>,
    /// The balanced sampler's stratum: the driving command and the scene's first perception situation.
    pub stratum: (DrivingCommand, Option<Situation>),
}

/// Scenes and the maps they use.
pub struct SceneSource<'a> {
    /// The scenes.
    pub scenes: &'a [Scene],
    /// Maps by name.
    pub maps: &'a BTreeMap<String, Map>,
    /// The world seed behind the photos' per-log weather (`None`: default look).
    pub world_seed: Option<u64>,
    /// The dataset's root, where the frames' stored images are read (`None`: every image is drawn).
    pub images: Option<&'a std::path::Path>,
}

/// Builds the samples of every `stride`-th scene with a full expert future, rendering in parallel. `tau`,
/// `gamma` give the mask weights of paired samples; `bev_targets` rasterizes the `L_bev` targets (training
/// samples of a run with the term; validation, stage 2 and the critic's data never read them).
pub fn build_samples(
    src: &SceneSource<'_>,
    config: &ActorConfig,
    tokenizer: &ActionTokenizer,
    paired: bool,
    bev_targets: bool,
    stride: usize,
    (tau, gamma): (f32, f32),
) -> Result<Vec<Sample>> {
    let spec = ObservationSpec::of(config, paired);
    let block = config.vlm.vision.patch_size * config.vlm.vision.spatial_merge_size;
    let chosen: Vec<&Scene> = src.scenes.iter().step_by(stride.max(1)).collect();
    let built: Vec<Option<Sample>> = chosen
        .par_iter()
        .map_init(CameraRenderer::default, |r, scene| -> Result<Option<Sample>> {
            let Some(target) = expert_target(tokenizer, scene)? else { return Ok(None) };
            let map = src.maps.get(&scene.map_name).ok_or_else(|| {
                TrainError::Input(format!("scene {}: map `{}` is not in the dataset", scene.token, scene.map_name))
            })?;
            let root = src.images.map(ImageRoot);
            let obs = observe(scene, map, &spec, weather_of(src.world_seed, &scene.log_name), root, r)?;
            let mask_weights = match &obs.raster_front {
                Some(t) => mask_weights(&teacher_token_means(t, block)?, tau, gamma),
                None => Vec::new(),
            };
            let bev_target = match config.bev_semantic.filter(|_| bev_targets) {
                Some(h) => crate::bev_target::bev_target(scene, map, &config.bev, h.sub)?,
                None => Vec::new(),
            };
            let situation = Situation::PERCEPTION.iter().copied().find(|p| scene.situations.contains(p));
            let stratum = (obs.command, situation);
            Ok(Some(Sample { token: scene.token.clone(), obs, target, mask_weights, bev_target, stratum }))
        })
        .collect::<Result<_>>()?;
    Ok(built.into_iter().flatten().collect())
}
