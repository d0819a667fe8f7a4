//! Action-to-vision attention over the front camera (paper §3.3, Fig. 4): where the action tokens look in the
//! teacher render and in the photo. One paired, teacher-forced pass (the expert's action tail) of the actor
//! returns the attention of the action queries over the camera keys in the `L_attn` layers; averaged over heads,
//! queries and layers and renormalised over the camera tokens, each image gets one weight per vision token on the
//! merged patch grid — what Render-Teacher Alignment's KL term compares.

use drivestack_model::actor::{Actor, ActorRequest};
use drivestack_model::tokenizer::TextTokenizer;
use drivestack_raster::{attention_overlay, grid};
use drivestack_scene::Scene;
use drivestack_tokenizer::ActionTokenizer;
use image::RgbImage;

use crate::error::{Result, TrainError};
use crate::observe::{expert_target, observe, weather_of, ImageRoot, ObservationSpec};
use crate::sample::SceneSource;

/// One image's attention grid.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraAttention {
    /// Weights per vision token, row-major `grid_h × grid_w`, summing to 1.
    pub weights: Vec<f32>,
    /// Tokens per row.
    pub grid_w: usize,
    /// Token rows.
    pub grid_h: usize,
}

/// The attention maps of a scene: the photo pass, the teacher pass, and both images.
pub struct AttentionPair {
    /// Over the photo (what the actor sees at inference).
    pub photo: CameraAttention,
    /// Over the teacher render.
    pub teacher: CameraAttention,
    /// The photo front image.
    pub photo_image: RgbImage,
    /// The teacher front image.
    pub teacher_image: RgbImage,
}

impl AttentionPair {
    /// The paper's Fig. 4 layout: teacher with its heat map on the left, the photo with its on the right.
    pub fn picture(&self, alpha: f32) -> Result<RgbImage> {
        let overlay = |img: &RgbImage, a: &CameraAttention| {
            attention_overlay(img, &a.weights, a.grid_w, a.grid_h, alpha)
                .map_err(|e| TrainError::Input(format!("attention picture: {e}")))
        };
        Ok(grid(&[overlay(&self.teacher_image, &self.teacher)?, overlay(&self.photo_image, &self.photo)?], 2, 8))
    }
}

/// The action-to-vision attention of `actor` on `scene` (its map, weather and stored images from `src`), in
/// decoder `layers` (those it does not have are skipped; none left is an error). `None` when the scene has no
/// full expert future to teacher-force.
pub fn camera_attention(
    actor: &Actor,
    tok: &TextTokenizer,
    codebook: &ActionTokenizer,
    src: &SceneSource<'_>,
    scene: &Scene,
    layers: &[usize],
) -> Result<Option<AttentionPair>> {
    let n_layers = actor.config.vlm.text.num_hidden_layers;
    let layers: Vec<usize> = layers.iter().copied().filter(|&l| l < n_layers).collect();
    if layers.is_empty() {
        return Err(TrainError::Input(format!("attention maps: none of the layers is below the decoder's {n_layers}")));
    }
    let Some(target) = expert_target(codebook, scene)? else { return Ok(None) };
    let map = src.maps.get(&scene.map_name).ok_or_else(|| {
        TrainError::Input(format!("scene {}: map `{}` is not in the dataset", scene.token, scene.map_name))
    })?;
    let spec = ObservationSpec::of(&actor.config, true);
    let mut renderer = drivestack_raster::CameraRenderer::default();
    let obs = observe(
        scene,
        map,
        &spec,
        weather_of(src.world_seed, &scene.log_name),
        src.images.map(ImageRoot),
        &mut renderer,
    )?;
    // The tail without its end id: the request appends it.
    let targets = target[..target.len().saturating_sub(1)].to_vec();
    let req = ActorRequest { targets: Some(targets), attention_layers: layers.clone(), ..Default::default() };
    let out = actor.forward(tok, &obs, &req)?;
    let c = &actor.config;
    let block = (c.vlm.vision.patch_size * c.vlm.vision.spatial_merge_size) as u32;
    let (grid_w, grid_h) = ((c.front_size.0 / block) as usize, (c.front_size.1 / block) as usize);
    let mut sums = [vec![0f32; grid_w * grid_h], vec![0f32; grid_w * grid_h]];
    for map in &out.attention {
        let probs = map.camera_probs();
        let [b, heads, queries, n_cam] = probs.dims();
        if b != 2 || n_cam != grid_w * grid_h {
            return Err(TrainError::Input(format!(
                "attention maps: expected 2 rows over {} camera tokens, got {b} over {n_cam}",
                grid_w * grid_h
            )));
        }
        let v: Vec<f32> =
            probs.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| TrainError::Input(format!("{e:?}")))?;
        for (row, sum) in sums.iter_mut().enumerate() {
            for hq in 0..heads * queries {
                let at = (row * heads * queries + hq) * n_cam;
                for (s, x) in sum.iter_mut().zip(&v[at..at + n_cam]) {
                    *s += x;
                }
            }
        }
    }
    let normalised = |w: Vec<f32>| {
        let total: f32 = w.iter().sum();
        let weights = if total > 0.0 { w.iter().map(|x| x / total).collect() } else { w };
        CameraAttention { weights, grid_w, grid_h }
    };
    let [photo, teacher] = sums;
    let teacher_image = obs
        .raster_front
        .as_ref()
        .map(drivestack_model::actor::ChwImage::to_rgb)
        .ok_or_else(|| TrainError::Input("the paired pass has no teacher".into()))?;
    Ok(Some(AttentionPair {
        photo: normalised(photo),
        teacher: normalised(teacher),
        photo_image: obs.front.to_rgb(),
        teacher_image,
    }))
}
