//! The DriveStack-VLA actor: Qwen3-VL (vision tower + decoder) with a BEV branch whose tokens enter the sequence
//! and whose layer-specific projections join the camera DeepStack memory `V_ℓ = [Z_cam_ℓ ; Z_bev_ℓ]`.
//!
//! One forward pass computes what a [`ActorRequest`] asks for and nothing else, with gradients when the weights
//! live on an autodiff device: action-token logits, last-layer hidden states with the environment-token positions
//! (for the critic), attention probabilities of chosen layers for the action queries (for L_attn), and the
//! projected camera-token embeddings (for L_mask). The paired pass (real and rasterized front image) is a batch
//! of two that shares the text, the BEV and everything else.

use std::ops::Range;
use std::path::Path;

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Tensor, TensorData};
use drivestack_scene::{Camera, DrivingCommand};
use drivestack_tokenizer::grammar::{Allowed, Grammar};
use drivestack_tokenizer::segment::TOKENS_PER_TRAJECTORY;

use super::bev::{BevEncoder, PreviousBev};
use super::config::{ActorConfig, BevMode};
use super::init::Init;
use super::projector::{new_bev_merger, project};
use super::prompt::{build_prompt, EgoEncoding, EgoState, PromptLayout, PromptSpec, SpecialIds, EGO_FEATURES};
use crate::checkpoint::training_weights;
use crate::error::{ModelError, Result};
use crate::generate::{decode_rows, GenerateConfig, Generation, LogitsProcessor, Sampler, Sampling};
use crate::layers::{gelu_erf, tensor_from, Dense};
use crate::model::{prefill_context, Qwen3Vl};
use crate::positions::{mrope_tables, rope_index, PositionIds};
use crate::text::{DeepStackInput, KvCache};
use crate::tokenizer::TextTokenizer;
use crate::vision::Merger;

/// A CHW uint8 image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChwImage {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// `3 * height * width` bytes, channel-major.
    pub data: Vec<u8>,
}

impl ChwImage {
    /// From an `image` crate RGB image.
    pub fn from_rgb(img: &image::RgbImage) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut data = vec![0u8; 3 * w * h];
        for (i, px) in img.pixels().enumerate() {
            for c in 0..3 {
                data[c * w * h + i] = px.0[c];
            }
        }
        ChwImage { width: w, height: h, data }
    }

    /// Back to an `image` crate RGB image (the inverse of [`ChwImage::from_rgb`]).
    pub fn to_rgb(&self) -> image::RgbImage {
        let (w, h) = (self.width, self.height);
        image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
            let at = |c: usize| self.data[c * w * h + y as usize * w + x as usize];
            image::Rgb([at(0), at(1), at(2)])
        })
    }
}

/// One observation.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Driving command.
    pub command: DrivingCommand,
    /// Ego state.
    pub ego: EgoState,
    /// Front image at the configured `front_size` (the real one).
    pub front: ChwImage,
    /// The rasterized front image for the paired pass (batch row 1), if any.
    pub raster_front: Option<ChwImage>,
    /// Images of the BEV cameras at the BEV image size, in `bev_cameras` order.
    pub bev_images: Vec<ChwImage>,
    /// Their calibrations for that image size ([`Camera::fitted`] for images drawn by the rasterizer, which fits
    /// the calibration that way; [`Camera::resized`] for plainly scaled photos).
    pub bev_calibrations: Vec<Camera>,
    /// The previous frame's BEV for the temporal self-attention.
    pub previous_bev: Option<PreviousBev>,
}

/// What a forward pass should compute.
#[derive(Debug, Clone, Default)]
pub struct ActorRequest {
    /// The 2S action ids to teacher-force (their end token is appended); `None` = the prompt only.
    pub targets: Option<Vec<u32>>,
    /// Logits of the positions that predict the action tail (`[B, 2S + 1, V]`; with no targets, the last
    /// prompt position's `[B, 1, V]`).
    pub action_logits: bool,
    /// Last-layer (final-norm) hidden states and the environment-token positions.
    pub hidden: bool,
    /// Decoder layers whose attention of the action queries over all keys to return.
    pub attention_layers: Vec<usize>,
    /// The camera-token embeddings after the merger (what the sequence receives).
    pub camera_embeddings: bool,
    /// Returns those embeddings as the merger's output on the tower's detached output: the same values, but a
    /// loss on them trains the merger (the projection) and not the vision tower (stage 1's
    /// `mask_grad = "merger"`; the paper's stage 1 trains the projection with the tower frozen, §3.3).
    pub camera_embeddings_merger_only: bool,
    /// Turns every DeepStack add off (camera and BEV), for ablations and tests.
    pub no_deepstack: bool,
}

/// One sample of a batched pass ([`Actor::forward_batch`]): an observation and, for teacher forcing, its 2S
/// action ids.
#[derive(Debug, Clone, Copy)]
pub struct BatchItem<'a> {
    /// The observation.
    pub obs: &'a Observation,
    /// The 2S action ids to teacher-force (the end token is appended), or `None`.
    pub targets: Option<&'a [u32]>,
}

/// Attention probabilities of one layer.
#[derive(Debug, Clone)]
pub struct AttentionMap {
    /// Decoder layer.
    pub layer: usize,
    /// `[B, heads, queries, keys]` over all keys; the queries are the action-tail positions (or the last
    /// prompt position without targets).
    pub probs: Tensor<4>,
    /// Key positions of the camera tokens (`probs.narrow(3, camera.start, camera.len())` is the camera slice).
    pub camera: Range<usize>,
}

impl AttentionMap {
    /// The camera-key slice `[B, heads, queries, N_cam]`.
    pub fn camera_probs(&self) -> Tensor<4> {
        self.probs.clone().narrow(3, self.camera.start, self.camera.len())
    }
}

/// What a forward pass returns.
pub struct ActorOutput {
    /// The sequence layout.
    pub layout: PromptLayout,
    /// MRoPE positions used.
    pub positions: PositionIds,
    /// See [`ActorRequest::action_logits`].
    pub action_logits: Option<Tensor<3>>,
    /// Final-norm hidden states `[B, L, D]`.
    pub hidden: Option<Tensor<3>>,
    /// Positions of the environment tokens (camera, then BEV).
    pub env_positions: Vec<usize>,
    /// One map per requested layer.
    pub attention: Vec<AttentionMap>,
    /// `[B, N_cam, D]`.
    pub camera_embeddings: Option<Tensor<3>>,
    /// The BEV maps `[N, H*W, C]`, one per observation (`N` = 1 for [`Actor::forward`]; item `k` of a batch is
    /// `narrow(0, k, 1)`): feed it as that observation's next frame's [`PreviousBev`]. `None` without BEV.
    pub bev: Option<Tensor<3>>,
}

/// The ego-state embedding (used in [`EgoEncoding::Embedding`]): a 2-layer MLP to the decoder width.
#[derive(Module, Debug)]
pub struct EgoEmbedding {
    /// Features -> D.
    pub fc1: Dense,
    /// D -> D.
    pub fc2: Dense,
}

/// The actor.
#[derive(Module, Debug)]
pub struct Actor {
    /// Vision tower, decoder and head.
    pub vlm: Qwen3Vl,
    /// The BEV encoder (absent in [`BevMode::NoBev`]).
    pub bev: Option<BevEncoder>,
    /// `P_bev` for the input BEV tokens.
    pub bev_merger: Option<Merger>,
    /// `P_bev` per DeepStack layer (empty unless [`BevMode::DeepStack`]).
    pub bev_deepstack: Vec<Merger>,
    /// The ego embedding (only in [`EgoEncoding::Embedding`]).
    pub ego_embed: Option<EgoEmbedding>,
    /// The BEV semantic head ([`ActorConfig::bev_semantic`]): `C -> channels · sub²` per BEV cell.
    pub bev_semantic: Option<Dense>,
    /// The configuration.
    #[module(skip)]
    pub config: ActorConfig,
    /// Marker ids.
    #[module(skip)]
    pub special: SpecialIds,
}

/// Encoded inputs shared by a forward pass and generation (embeddings with camera, BEV and ego rows filled in,
/// the DeepStack memory, positions): what the encoders produce before the decoder runs.
pub struct Prepared {
    layout: PromptLayout,
    positions: PositionIds,
    /// Per row, which keys are padding (`None` when no row is padded).
    padding: Option<Vec<Vec<bool>>>,
    h: Tensor<3>,
    deepstack: DeepStackInput,
    camera_embeddings: Tensor<3>,
    bev: Option<Tensor<3>>,
}

/// Concatenates `base` rows with `parts` spliced in at their ranges (disjoint, in any order): `[B, L, D]`.
fn splice(base: Tensor<3>, mut parts: Vec<(Range<usize>, Tensor<3>)>) -> Tensor<3> {
    let l = base.dims()[1];
    parts.sort_by_key(|(r, _)| r.start);
    let mut pieces = Vec::new();
    let mut at = 0;
    for (r, t) in parts {
        assert!(r.is_empty() || r.start >= at, "spliced row ranges overlap at {}", r.start);
        if r.is_empty() {
            continue;
        }
        if r.start > at {
            pieces.push(base.clone().narrow(1, at, r.start - at));
        }
        pieces.push(t);
        at = r.end;
    }
    if at < l {
        pieces.push(base.narrow(1, at, l - at));
    }
    Tensor::cat(pieces, 1)
}

/// An error about batch item `k`, saying which.
fn in_item(k: usize, e: ModelError) -> ModelError {
    match e {
        ModelError::Input(m) => ModelError::Input(format!("batch item {k}: {m}")),
        other => ModelError::Input(format!("batch item {k}: {other}")),
    }
}

/// Normalises CHW bytes to `[-1, 1]` floats.
fn normalized(img: &ChwImage) -> Vec<f32> {
    img.data.iter().map(|&v| v as f32 / 127.5 - 1.0).collect()
}

impl Actor {
    /// A fresh actor for training from scratch: the decoder and vision tower in the usual transformer
    /// initialisation ([`training_weights`]: std 0.02, residual projections scaled by `1/√(2·layers)`), the BEV
    /// parts from `seed + 1`. With the O(1) test checkpoint instead ([`crate::checkpoint::random_weights`] with
    /// the embedding rescaled to 0.02), the first SFT recipe's held-out ADE / FDE after 330 steps was
    /// 1.66 / 3.03 m; with this one 1.31 / 2.37 m.
    pub fn new(config: ActorConfig, special: SpecialIds, seed: u64, device: &Device) -> Result<Self> {
        config.validate()?;
        let w = training_weights(&config.vlm, seed);
        let vlm = Qwen3Vl::from_weights(config.vlm.clone(), &w, device)?;
        Self::with_vlm(vlm, config, special, seed.wrapping_add(1))
    }

    /// The actor around an existing (e.g. pretrained) Qwen3-VL; the BEV parts and the ego embedding are fresh
    /// from `seed`.
    pub fn with_vlm(vlm: Qwen3Vl, config: ActorConfig, special: SpecialIds, seed: u64) -> Result<Self> {
        config.validate()?;
        if vlm.config != config.vlm {
            return Err(ModelError::Input("the Qwen3-VL's configuration differs from the actor's".into()));
        }
        let device = vlm.device();
        let mut init = Init::new(seed, &device);
        let d = config.vlm.text.hidden_size;
        let c = config.bev.dim();
        let (bev, bev_merger) = if config.mode.has_bev_tokens() {
            (Some(BevEncoder::new(&config.bev, &mut init)?), Some(new_bev_merger(&mut init, c, d, false)))
        } else {
            (None, None)
        };
        let bev_deepstack = if config.mode == BevMode::DeepStack {
            config.deepstack_layers().iter().map(|_| new_bev_merger(&mut init, c, d, true)).collect()
        } else {
            Vec::new()
        };
        let ego_embed = (config.ego == EgoEncoding::Embedding)
            .then(|| EgoEmbedding { fc1: init.dense(EGO_FEATURES, d, true), fc2: init.dense(d, d, true) });
        // Drawn last, so the other parts' weights do not depend on whether there is a head.
        let bev_semantic = config.bev_semantic.map(|h| init.dense(c, h.outputs(), true));
        Ok(Actor { vlm, bev, bev_merger, bev_deepstack, ego_embed, bev_semantic, config, special })
    }

    /// The BEV semantic head's logits `[N, H*W, channels · sub²]` for BEV maps `[N, H*W, C]`
    /// ([`ActorOutput::bev`]); `None` without a head.
    pub fn bev_semantic_logits(&self, bev: Tensor<3>) -> Option<Tensor<3>> {
        self.bev_semantic.as_ref().map(|head| head.forward(bev))
    }

    /// Loads a Hugging Face Qwen3-VL checkpoint directory into the actor: the tower and decoder from the
    /// checkpoint, the embedding and head extended with fresh rows for the action tokens when the checkpoint's
    /// vocabulary is shorter than the action layout, the BEV parts fresh from `seed`. `config.vlm` is replaced by
    /// the checkpoint's configuration (with the extended vocabulary).
    pub fn from_pretrained(
        dir: &Path,
        mut config: ActorConfig,
        tokenizer: &TextTokenizer,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        let mut vlm = Qwen3Vl::load_dir(dir, device)?;
        let need = config.vocab.len() as usize;
        if vlm.config.text.vocab_size < need {
            extend_vocab(&mut vlm, need, seed)?;
        }
        config.vlm = vlm.config.clone();
        let special = SpecialIds::from_tokenizer(tokenizer)?;
        Self::with_vlm(vlm, config, special, seed.wrapping_add(1))
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.vlm.device()
    }

    /// The prompt layout of an observation (`targets`: the 2S action ids to append).
    pub fn layout(&self, tok: &TextTokenizer, obs: &Observation, targets: Option<&[u32]>) -> Result<PromptLayout> {
        let c = &self.config;
        let spec = PromptSpec {
            command: obs.command,
            ego: obs.ego,
            ego_encoding: c.ego,
            camera_grid: c.camera_grid(),
            bev_grid: c.mode.has_bev_tokens().then_some([1, c.bev.bev_h, c.bev.bev_w]),
            merge: c.vlm.vision.spatial_merge_size,
        };
        build_prompt(tok, &self.special, &spec, targets, &c.vocab)
    }

    /// The BEV map `[1, H*W, C]` of an observation (`None` without BEV branch).
    pub fn encode_bev(&self, obs: &Observation) -> Result<Option<Tensor<3>>> {
        self.encode_bev_batch(&[obs])
    }

    /// The BEV maps `[N, H*W, C]` of `N` observations (`None` without BEV branch). Observations that share their
    /// calibrations and have no previous BEV go through the encoder as one batch; otherwise each is encoded on its
    /// own (the pillar projection and the ego-motion alignment are per sample) and the maps are concatenated.
    pub fn encode_bev_batch(&self, obs: &[&Observation]) -> Result<Option<Tensor<3>>> {
        let Some(enc) = &self.bev else { return Ok(None) };
        let bc = &self.config.bev;
        let (w, h) = (bc.image_size.0 as usize, bc.image_size.1 as usize);
        for (k, o) in obs.iter().enumerate() {
            if o.bev_images.len() != bc.cameras || o.bev_images.iter().any(|i| (i.width, i.height) != (w, h)) {
                let got: Vec<String> = o.bev_images.iter().map(|i| format!("{}x{}", i.width, i.height)).collect();
                return Err(ModelError::Input(format!(
                    "observation {k}: the BEV encoder needs {} images of {w}x{h}, got [{}]",
                    bc.cameras,
                    got.join(", ")
                )));
            }
        }
        let Some(first) = obs.first() else { return Err(ModelError::Input("no observation to encode".into())) };
        let images = |group: &[&Observation]| {
            let data: Vec<f32> = group.iter().flat_map(|o| o.bev_images.iter().flat_map(normalized)).collect();
            tensor_from(data, [group.len() * bc.cameras, 3, h, w], &self.device())
        };
        let shared = obs.iter().all(|o| o.previous_bev.is_none() && o.bev_calibrations == first.bev_calibrations);
        super::passes::count(|c| c.bev_encoder += 1);
        if shared {
            return enc.forward(images(obs), &first.bev_calibrations, None).map(Some);
        }
        let maps = obs
            .iter()
            .map(|o| enc.forward(images(std::slice::from_ref(o)), &o.bev_calibrations, o.previous_bev.as_ref()))
            .collect::<Result<Vec<_>>>()?;
        Ok(Some(Tensor::cat(maps, 0)))
    }

    /// The front images' vision features of one observation: main merger output `[B * N_cam, D]` and the
    /// DeepStack taps (`B` = 2 with a rasterized front image).
    pub fn encode_front(&self, obs: &Observation) -> Result<crate::vision::VisionOutput> {
        self.encode_fronts(std::iter::once(&obs.front).chain(obs.raster_front.as_ref()).collect())
    }

    /// Vision features of front images, in order: `[N * N_cam, D]` and the DeepStack taps.
    fn encode_fronts(&self, images: Vec<&ChwImage>) -> Result<crate::vision::VisionOutput> {
        let c = &self.config;
        let proc = crate::preprocess::ImageProcessorConfig {
            patch_size: c.vlm.vision.patch_size,
            temporal_patch_size: c.vlm.vision.temporal_patch_size,
            merge_size: c.vlm.vision.spatial_merge_size,
            ..Default::default()
        };
        let (fw, fh) = (c.front_size.0 as usize, c.front_size.1 as usize);
        let mut rows = Vec::new();
        let mut grids = Vec::new();
        for img in images {
            if (img.width, img.height) != (fw, fh) {
                return Err(ModelError::Input(format!(
                    "front images must be {fw}x{fh}, got {}x{}",
                    img.width, img.height
                )));
            }
            let p = crate::preprocess::patchify(&img.data, fh, fw, &proc)?;
            rows.extend(p.pixel_values.data);
            grids.push(p.grid_thw);
        }
        let n: usize = grids.iter().map(|g| g[1] * g[2]).sum();
        let pixels = tensor_from(rows, [n, c.vlm.vision.patch_dim()], &self.device());
        super::passes::count(|c| c.vision_encoder += 1);
        self.vlm.visual.forward(pixels, &grids, None)
    }

    /// Runs the encoders and builds the decoder inputs of `obs` for `req`.
    pub fn prepare(&self, tok: &TextTokenizer, obs: &Observation, req: &ActorRequest) -> Result<Prepared> {
        self.prepare_batch(tok, &[BatchItem { obs, targets: req.targets.as_deref() }], req)
    }

    /// Runs the encoders and builds the decoder inputs of several samples as one batch (`req.targets` is not
    /// read: each item carries its own). Prompts of different text lengths (commands, ego numbers) are padded
    /// with masked tokens ([`PromptLayout::pad`]), so each row computes what its single pass computes; the items
    /// must be all teacher-forced or all not. An item with a rasterized front image contributes two rows that
    /// share its BEV and ego state (the paired pass). The prepared layout is the first item's, padded.
    pub fn prepare_batch(&self, tok: &TextTokenizer, items: &[BatchItem<'_>], req: &ActorRequest) -> Result<Prepared> {
        let device = self.device();
        if items.is_empty() {
            return Err(ModelError::Input("an empty batch".into()));
        }
        let mut layouts = Vec::with_capacity(items.len());
        for (k, it) in items.iter().enumerate() {
            layouts.push(self.layout(tok, it.obs, it.targets).map_err(|e| in_item(k, e))?);
        }
        // Prompts whose variable text (command, ego numbers) tokenizes to fewer ids are padded at `pad_at` with
        // masked tokens, so every row's camera, BEV, ego and tail ranges coincide.
        let lengths: Vec<usize> = layouts.iter().map(|l| l.ids.len()).collect();
        let longest = lengths.iter().copied().max().unwrap_or(0);
        for lay in &mut layouts {
            let n = longest - lay.ids.len();
            lay.pad(n, self.special.im_end);
        }
        let layout = layouts[0].clone();
        for (k, lay) in layouts.iter().enumerate().skip(1) {
            let same = lay.types == layout.types
                && lay.camera == layout.camera
                && lay.bev == layout.bev
                && lay.ego == layout.ego
                && lay.tail == layout.tail;
            if !same {
                return Err(ModelError::Input(format!(
                    "batch item {k} has another prompt layout than item 0 ({} against {} tokens) that padding cannot \
                     align: one is teacher-forced (has targets) and the other not; batch only samples that are all \
                     teacher-forced or all not",
                    lengths[k], lengths[0]
                )));
            }
        }
        let padded = layouts.iter().any(|l| !l.padding.is_empty());
        let mut ids = Vec::new();
        // Attention masks only when some row is padded (the common unpadded batch builds none).
        let mut masks = Vec::new();
        // Which item each batch row belongs to.
        let mut row_item = Vec::new();
        for (k, (it, lay)) in items.iter().zip(&layouts).enumerate() {
            let rows = if it.obs.raster_front.is_some() { 2 } else { 1 };
            for _ in 0..rows {
                ids.push(lay.ids.clone());
                if padded {
                    masks.push(lay.attention_mask());
                }
                row_item.push(k as i64);
            }
        }
        let padding: Option<Vec<Vec<bool>>> =
            padded.then(|| masks.iter().map(|m| m.iter().map(|&x| x == 0).collect()).collect());
        let b = ids.len();
        let l = layout.ids.len();
        let d = self.config.vlm.text.hidden_size;
        // Per-item tensors `[N, .., ..]` to per-row ones `[B, .., ..]` (only paired items repeat a row).
        let row_index = (b != items.len())
            .then(|| Tensor::<1, burn::tensor::Int>::from_data(TensorData::new(row_item, [b]), &device));
        let per_row = |t: Tensor<3>| -> Tensor<3> {
            match &row_index {
                Some(idx) => t.select(0, idx.clone()),
                None => t,
            }
        };
        let fronts =
            items.iter().flat_map(|it| std::iter::once(&it.obs.front).chain(it.obs.raster_front.as_ref())).collect();
        let vis = self.encode_fronts(fronts)?;
        let n_cam = layout.camera.len();
        let cam = vis.embeds.reshape([b, n_cam, d]);
        let cam_out = if req.camera_embeddings && req.camera_embeddings_merger_only {
            self.vlm.visual.merger.forward(vis.hidden.clone().detach()).0.reshape([b, n_cam, d])
        } else {
            cam.clone()
        };
        let observations: Vec<&Observation> = items.iter().map(|it| it.obs).collect();
        let bev = self.encode_bev_batch(&observations)?;
        let bev_tokens = match (&bev, &self.bev_merger) {
            (Some(map), Some(m)) => {
                Some(per_row(project(m, map.clone(), self.config.bev.bev_h, self.config.bev.bev_w)))
            }
            _ => None,
        };
        let base = self.vlm.text.embed(&ids, &device);
        let mut parts = Vec::new();
        if let (Some(pos), Some(e)) = (layout.ego, &self.ego_embed) {
            let f: Vec<f32> = items.iter().flat_map(|it| it.obs.ego.features()).collect();
            let f = tensor_from(f, [items.len(), 1, EGO_FEATURES], &device);
            parts.push((pos..pos + 1, per_row(e.fc2.forward(gelu_erf(e.fc1.forward(f))))));
        }
        parts.push((layout.camera.clone(), cam));
        if let Some(t) = bev_tokens {
            parts.push((layout.bev.clone(), t));
        }
        let h = splice(base, parts);
        // DeepStack memory V_ℓ = [Z_cam_ℓ ; Z_bev_ℓ] placed at the camera and BEV rows, zeros elsewhere.
        let mut placed = Vec::new();
        if !req.no_deepstack {
            for (k, zc) in vis.deepstack.into_iter().enumerate() {
                let mut parts = vec![(layout.camera.clone(), zc.reshape([b, n_cam, d]))];
                if let (Some(map), Some(m)) = (&bev, self.bev_deepstack.get(k)) {
                    let zb = project(m, map.clone(), self.config.bev.bev_h, self.config.bev.bev_w);
                    parts.push((layout.bev.clone(), per_row(zb)));
                }
                placed.push(splice(Tensor::zeros([b, l, d], &device), parts));
            }
        }
        let types = vec![layout.types.clone(); b];
        let grids: Vec<[usize; 3]> = (0..b).flat_map(|_| layout.grids.iter().copied()).collect();
        let mask = padded.then_some(masks);
        let positions = rope_index(&types, mask.as_deref(), &grids, self.config.vlm.vision.spatial_merge_size)?;
        Ok(Prepared {
            layout,
            positions,
            padding,
            h,
            deepstack: DeepStackInput { placed },
            camera_embeddings: cam_out,
            bev,
        })
    }

    /// Runs the decoder over prepared inputs; returns final-norm hidden states and the requested attention maps.
    fn decode_prepared(
        &self,
        p: &Prepared,
        attention_layers: &[usize],
        query_rows: Range<usize>,
        mut cache: Option<&mut KvCache>,
    ) -> (Tensor<3>, Vec<(usize, Tensor<4>)>) {
        let device = self.device();
        let [b, l, _] = p.h.dims();
        let hd = self.config.vlm.text.head_dim;
        let (cos, sin) = mrope_tables(&self.config.vlm.text, &p.positions.ids);
        let ctx = prefill_context(cos, sin, [b, l, hd], p.padding.as_deref(), &device);
        if let Some(c) = cache.as_deref_mut() {
            c.rope_deltas = p.positions.rope_deltas.clone();
            c.key_padding = p.padding.clone();
        }
        let (hidden, maps) =
            self.vlm.text.forward_attn(p.h.clone(), &ctx, cache, Some(&p.deepstack), None, attention_layers);
        let maps = maps.into_iter().map(|(i, pr)| (i, pr.narrow(2, query_rows.start, query_rows.len()))).collect();
        (hidden, maps)
    }

    /// One forward pass computing what `req` asks for.
    pub fn forward(&self, tok: &TextTokenizer, obs: &Observation, req: &ActorRequest) -> Result<ActorOutput> {
        let p = self.prepare(tok, obs, req)?;
        self.forward_prepared(p, req)
    }

    /// One forward pass over a batch of samples of equal prompt layout ([`Actor::prepare_batch`]; `req.targets`
    /// is not read, each item carries its own). The logits, hidden states, attention maps and camera embeddings
    /// have one row per item in order, two for an item with a rasterized front image; the BEV maps have one row
    /// per item; the layout's ids are item 0's. The decoder and the vision tower run once for the batch, the BEV
    /// encoder too when the items share their calibrations and have no previous BEV (else once per item).
    pub fn forward_batch(
        &self,
        tok: &TextTokenizer,
        items: &[BatchItem<'_>],
        req: &ActorRequest,
    ) -> Result<ActorOutput> {
        let p = self.prepare_batch(tok, items, req)?;
        self.forward_prepared(p, req)
    }

    fn forward_prepared(&self, p: Prepared, req: &ActorRequest) -> Result<ActorOutput> {
        let l = p.layout.ids.len();
        // The positions that predict the tail (each token is predicted by the one before it).
        let rows = if p.layout.tail.is_empty() { l - 1..l } else { p.layout.tail.start - 1..p.layout.tail.end - 1 };
        if let Some(&bad) = req.attention_layers.iter().find(|&&i| i >= self.config.vlm.text.num_hidden_layers) {
            return Err(ModelError::Input(format!("no decoder layer {bad}")));
        }
        let (hidden, maps) = self.decode_prepared(&p, &req.attention_layers, rows.clone(), None);
        let action_logits =
            req.action_logits.then(|| self.vlm.text.head(hidden.clone().narrow(1, rows.start, rows.len())));
        let attention = maps
            .into_iter()
            .map(|(layer, probs)| AttentionMap { layer, probs, camera: p.layout.camera.clone() })
            .collect();
        Ok(ActorOutput {
            env_positions: p.layout.env_positions(),
            hidden: req.hidden.then_some(hidden),
            action_logits,
            attention,
            camera_embeddings: req.camera_embeddings.then_some(p.camera_embeddings),
            bev: p.bev,
            positions: p.positions,
            layout: p.layout,
        })
    }
}

/// The shared prefix of generation: the prompt's KV cache and the logits of its last position.
pub struct ActorPrefix {
    /// KV cache of the prompt.
    pub cache: KvCache,
    /// `[B, V]` logits predicting the first action token.
    pub logits: Tensor<2>,
    /// The prompt layout.
    pub layout: PromptLayout,
    /// The environment tokens `E = H[K_env]` `[B, N_env, D]`: the final-norm hidden states at the camera and BEV
    /// positions, which the critic reads (paper §3.5) — taken from this pass, not from a second one. `None` when
    /// the prompt has neither camera nor BEV tokens.
    pub env: Option<Tensor<3>>,
    /// The BEV maps `[N, H*W, C]` this pass encoded (as [`ActorOutput::bev`]); `None` without BEV.
    pub bev: Option<Tensor<3>>,
}

/// How action tokens are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionDecoding {
    /// The most likely allowed token.
    Greedy,
    /// Sampling at `temperature` from ChaCha8 streams seeded with `seed`, one stream per row (the row index is
    /// the stream id, so candidates of one prompt differ and each is reproducible on its own).
    Sample {
        /// Softmax temperature (> 0).
        temperature: f32,
        /// Seed.
        seed: u64,
    },
}

impl ActionDecoding {
    /// The generic generator's token choice for this decoding.
    pub fn sampling(self) -> Sampling {
        match self {
            ActionDecoding::Greedy => Sampling::Greedy,
            ActionDecoding::Sample { temperature, seed } => {
                Sampling::Sample { temperature, top_k: 0, top_p: 1.0, seed }
            }
        }
    }
}

/// The action-tail grammar as a logits processor: at each step the allowed ids are one contiguous range (scale
/// tokens at even steps, code tokens at odd ones, [`Grammar::allowed_at`]), given as the step's window.
struct TailGrammar(Grammar);

impl LogitsProcessor for TailGrammar {
    fn process(&mut self, _row: usize, _generated: &[u32], _logits: &mut [f32]) {}

    fn window(&self, step: usize) -> Option<Range<u32>> {
        match self.0.allowed_at(step) {
            Some(Allowed::Scales(r) | Allowed::Codes(r)) => Some(r),
            _ => None,
        }
    }
}

impl Actor {
    /// Prefills the prompt of `obs` (no action tail) and keeps its cache.
    pub fn prefill(&self, tok: &TextTokenizer, obs: &Observation) -> Result<ActorPrefix> {
        let p = self.prepare(tok, obs, &ActorRequest::default())?;
        Ok(self.prefill_prepared(&p))
    }

    /// The decoder part of [`Actor::prefill`] on inputs from [`Actor::prepare`] (made without targets).
    pub fn prefill_prepared(&self, p: &Prepared) -> ActorPrefix {
        let l = p.layout.ids.len();
        let mut cache = KvCache::new(self.config.vlm.text.num_hidden_layers);
        super::passes::count(|c| c.prefill += 1);
        let (hidden, _) = self.decode_prepared(p, &[], l - 1..l, Some(&mut cache));
        let env = crate::critic::environment_tokens(hidden.clone(), &p.layout.env_positions()).ok();
        let logits = self.vlm.text.head(hidden.narrow(1, l - 1, 1));
        let [b, _, v] = logits.dims();
        ActorPrefix { cache, logits: logits.reshape([b, v]), layout: p.layout.clone(), env, bev: p.bev.clone() }
    }

    /// Decodes one 2S-token action tail per row of `prefix` (the prefix is not consumed: its cache is forked,
    /// so further candidates reuse it), through the generic decoding loop ([`decode_rows`]) with the tail grammar
    /// as the logits window. Returns per row the ids and their log-probabilities under the decoding's
    /// distribution (the grammar-masked softmax at the temperature); the end token is not decoded.
    pub fn decode_actions(&self, prefix: &ActorPrefix, decoding: ActionDecoding) -> Result<Generation> {
        self.decode_from(prefix.cache.clone(), prefix.logits.clone(), decoding, true)
    }

    /// `n` action tails of one prompt: row `row` of `prefix` forked `n` times (its keys and values shared, not
    /// recomputed), sampled with per-candidate streams — the G candidates of GRPO and of the critic.
    pub fn decode_candidates(
        &self,
        prefix: &ActorPrefix,
        row: usize,
        n: usize,
        decoding: ActionDecoding,
    ) -> Result<Generation> {
        self.decode_candidates_with(prefix, row, n, decoding, true)
    }

    /// [`Actor::decode_candidates`] with the tail grammar as a switch. With `grammar` off the whole vocabulary
    /// is sampled (what stage 2's format reward needs: paper supplementary S2) for up to 2S + 1 tokens, a row
    /// stopping at the end token, which its tokens then include; the log-probabilities are those of the
    /// unmasked softmax at the temperature. With it on, exactly 2S grammatical tokens and no end token.
    pub fn decode_candidates_with(
        &self,
        prefix: &ActorPrefix,
        row: usize,
        n: usize,
        decoding: ActionDecoding,
        grammar: bool,
    ) -> Result<Generation> {
        let b = prefix.cache.batch();
        if row >= b {
            return Err(ModelError::Input(format!("row {row} of a {b}-row prefix")));
        }
        let [_, v] = prefix.logits.dims();
        let first = prefix.logits.clone().narrow(0, row, 1).expand([n, v]);
        self.decode_from(prefix.cache.fork(row, n), first, decoding, grammar)
    }

    /// The log-likelihood of each of `tails` (token ids generated after the prompt of row `row` of `prefix`) under
    /// the distribution [`Actor::decode_candidates_with`] samples from: per token `log_softmax(logits / T)` of
    /// the whole vocabulary, or with `grammar` of the step's grammar window, summed over the tail's tokens
    /// (`[n]`, one per tail). One teacher-forced pass: the prefix's cache is forked into `n` rows and the tails,
    /// right-padded to one length (causal attention keeps the padding out of the real positions), go through the
    /// decoder together. On an autodiff device the result carries the gradient through the decoder and the
    /// prefix (stage 2's `log π_θ(a_i | o)`, paper §3.4).
    pub fn sequence_logprobs(
        &self,
        prefix: &ActorPrefix,
        row: usize,
        tails: &[Vec<u32>],
        temperature: f32,
        grammar: bool,
    ) -> Result<Tensor<1>> {
        let b = prefix.cache.batch();
        if row >= b {
            return Err(ModelError::Input(format!("row {row} of a {b}-row prefix")));
        }
        if !(temperature.is_finite() && temperature > 0.0) {
            return Err(ModelError::Input(format!("temperature {temperature} must be finite and > 0")));
        }
        let n = tails.len();
        let longest = tails.iter().map(Vec::len).max().unwrap_or(0);
        if n == 0 || tails.iter().any(Vec::is_empty) {
            return Err(ModelError::Input("log-probabilities of an empty tail or of no tail".into()));
        }
        let limit = TOKENS_PER_TRAJECTORY + usize::from(!grammar);
        if longest > limit {
            return Err(ModelError::Input(format!("a tail of {longest} tokens; the action tail has at most {limit}")));
        }
        let [_, v] = prefix.logits.dims();
        let device = self.device();
        let first = prefix.logits.clone().narrow(0, row, 1).expand([n, v]).reshape([n, 1, v]);
        let logits = if longest > 1 {
            let pad = self.config.vocab.end_id;
            let fed: Vec<Vec<u32>> =
                tails.iter().map(|t| (0..longest - 1).map(|k| t.get(k).copied().unwrap_or(pad)).collect()).collect();
            let mut cache = prefix.cache.fork(row, n);
            Tensor::cat(vec![first, self.vlm.extend(&fed, &mut cache)?], 1)
        } else {
            first
        };
        let logits = logits.div_scalar(temperature);
        let gather = |logp: Tensor<3>, ids: Vec<i64>, steps: usize| -> Tensor<2> {
            let idx = Tensor::<3, burn::tensor::Int>::from_data(TensorData::new(ids, [n, steps, 1]), &device);
            logp.gather(2, idx).reshape([n, steps])
        };
        let picked = if grammar {
            let g = Grammar::new(self.config.vocab);
            let mut cols = Vec::with_capacity(longest);
            for step in 0..longest {
                let window = match g.allowed_at(step) {
                    Some(Allowed::Scales(r) | Allowed::Codes(r)) => r,
                    _ => return Err(ModelError::Input(format!("the action grammar allows nothing at step {step}"))),
                };
                let mut ids = Vec::with_capacity(n);
                for t in tails {
                    let id = t.get(step).copied().unwrap_or(window.start);
                    if !window.contains(&id) {
                        return Err(ModelError::Input(format!(
                            "id {id} at step {step} is outside the grammar's window {window:?}"
                        )));
                    }
                    ids.push((id - window.start) as i64);
                }
                let slice = logits.clone().narrow(1, step, 1).narrow(2, window.start as usize, window.len());
                cols.push(gather(activation::log_softmax(slice, 2), ids, 1));
            }
            Tensor::cat(cols, 1)
        } else {
            let ids: Vec<i64> =
                tails.iter().flat_map(|t| (0..longest).map(move |k| t.get(k).map_or(0, |&x| x as i64))).collect();
            gather(activation::log_softmax(logits, 2), ids, longest)
        };
        let mask: Vec<f32> =
            tails.iter().flat_map(|t| (0..longest).map(move |k| f32::from(u8::from(k < t.len())))).collect();
        let mask = Tensor::<2>::from_data(TensorData::new(mask, [n, longest]), &device);
        Ok((picked * mask).sum_dim(1).reshape([n]))
    }

    fn decode_from(
        &self,
        mut cache: KvCache,
        first: Tensor<2>,
        decoding: ActionDecoding,
        grammar: bool,
    ) -> Result<Generation> {
        let n = first.dims()[0];
        let config = GenerateConfig {
            max_new_tokens: TOKENS_PER_TRAJECTORY + usize::from(!grammar),
            sampling: decoding.sampling(),
            eos_token_ids: if grammar { Vec::new() } else { vec![self.config.vocab.end_id] },
        };
        let mut samplers: Vec<Sampler> = (0..n).map(|r| Sampler::new(config.sampling, r as u64)).collect();
        let mut tail = TailGrammar(Grammar::new(self.config.vocab));
        let processor: Option<&mut dyn LogitsProcessor> = if grammar { Some(&mut tail) } else { None };
        let step = |next: &[u32]| {
            super::passes::count(|c| c.decode_step += 1);
            self.vlm.decode(next, &mut cache)
        };
        decode_rows(first, step, &mut samplers, &config, processor)
    }
}

/// Appends rows for ids `[V, new)` to the embedding (and columns to the head): `N(0, s²)` with `s` the embedding's
/// own standard deviation, seeded; a tied head gets the same new rows. Errors when the embedding cannot be read
/// back as f32 (its statistics would be made up).
pub fn extend_vocab(vlm: &mut Qwen3Vl, new: usize, seed: u64) -> Result<()> {
    let device = vlm.device();
    let embed = vlm.text.embed_tokens.val();
    let [v, d] = embed.dims();
    if new <= v {
        return Ok(());
    }
    let host: Vec<f32> = embed.clone().into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| {
        ModelError::Input(format!("extending the vocabulary: the token embedding does not read back as f32: {e:?}"))
    })?;
    let mean = host.iter().map(|&x| x as f64).sum::<f64>() / host.len().max(1) as f64;
    let var = host.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / host.len().max(1) as f64;
    let mut init = Init::new(seed, &device);
    let rows = init.gaussian([new - v, d], var.sqrt() as f32);
    if let Some(head) = &vlm.text.lm_head {
        let cols = init.gaussian([d, new - v], 1.0 / (d as f32).sqrt());
        let head = Tensor::cat(vec![head.val(), cols], 1);
        vlm.text.lm_head = Some(Param::from_tensor(Tensor::from_data(head.into_data(), &device)));
    }
    let embed = Tensor::cat(vec![embed, rows], 0);
    vlm.text.embed_tokens = Param::from_tensor(Tensor::from_data(embed.into_data(), &device));
    vlm.config.text.vocab_size = new;
    Ok(())
}

/// Mean cross-entropy of the action logits `[B, T, V]` against `targets[b][t]` (the 2S ids and the end id).
///
/// # Panics
/// When `targets` is not `B` rows of `T` ids (a paired item has two logit rows, so it needs its targets twice).
pub fn action_cross_entropy(logits: Tensor<3>, targets: &[Vec<u32>]) -> Tensor<1> {
    let device = logits.device();
    let [b, t, _] = logits.dims();
    assert!(
        targets.len() == b && targets.iter().all(|r| r.len() == t),
        "action_cross_entropy: logits have {b} rows of {t} positions, targets {} rows of {:?} ids",
        targets.len(),
        targets.iter().map(Vec::len).collect::<Vec<_>>()
    );
    let flat: Vec<i64> = targets.iter().flat_map(|r| r.iter().map(|&x| x as i64)).collect();
    let idx = burn::tensor::Tensor::<3, burn::tensor::Int>::from_data(TensorData::new(flat, [b, t, 1]), &device);
    let logp = activation::log_softmax(logits, 2);
    let picked = logp.gather(2, idx);
    picked.mean().neg().reshape([1])
}

#[cfg(test)]
mod tests {
    use super::splice;
    use crate::cpu_device;
    use burn::tensor::{Tensor, TensorData};

    #[test]
    fn a_chw_image_goes_back_to_the_rgb_image_it_came_from() {
        let img = image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8, 10 + y as u8, (x * y) as u8]));
        let chw = super::ChwImage::from_rgb(&img);
        assert_eq!(chw.data[..5], [0, 1, 2, 3, 4], "channel-major: the red row first");
        assert_eq!(chw.to_rgb(), img);
    }

    fn rows(values: &[f32]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(values.to_vec(), [1, values.len(), 1]), &cpu_device())
    }

    #[test]
    fn splice_places_parts_at_their_rows_in_any_order() {
        let base = rows(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let expect = vec![0.0, 10.0, 2.0, 30.0, 40.0, 5.0];
        let forward = splice(base.clone(), vec![(1..2, rows(&[10.0])), (3..5, rows(&[30.0, 40.0]))]);
        let backward = splice(base, vec![(3..5, rows(&[30.0, 40.0])), (1..2, rows(&[10.0]))]);
        for t in [forward, backward] {
            assert_eq!(t.into_data().try_to_vec::<f32>().expect("f32"), expect);
        }
    }
}
