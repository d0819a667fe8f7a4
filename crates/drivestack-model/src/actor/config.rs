//! The actor's configuration: the Qwen3-VL backbone, the BEV encoder, the action vocabulary and the switches of
//! the paper's ablations (Table VI: no BEV / BEV as input tokens only / BEV DeepStack).

use drivestack_scene::CameraName;
use drivestack_tokenizer::vocab::Vocabulary;
use serde::{Deserialize, Serialize};

use super::bev::BevConfig;
use super::prompt::EgoEncoding;
use crate::config::Qwen3VlConfig;
use crate::error::{ModelError, Result};

/// Where BEV information enters the decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BevMode {
    /// No BEV branch: camera tokens (and their DeepStack) only.
    NoBev,
    /// BEV tokens in the input sequence, no BEV DeepStack memory.
    InputOnly,
    /// BEV tokens in the input and `Z_bev_ℓ` in the DeepStack memory of every injected layer (the paper's
    /// default).
    DeepStack,
}

impl BevMode {
    /// Whether the sequence carries BEV tokens.
    pub fn has_bev_tokens(self) -> bool {
        !matches!(self, BevMode::NoBev)
    }
}

/// The BEV semantic head: a linear map from each BEV cell's feature to `channels` semantic planes at
/// `sub × sub` pixels per cell (an auxiliary training target of the BEV encoder; planning never reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BevSemantic {
    /// Semantic planes predicted per pixel.
    pub channels: usize,
    /// Pixels per BEV cell along each side.
    pub sub: usize,
}

impl BevSemantic {
    /// Outputs per BEV cell (`channels · sub²`), in `[channel][sub-row][sub-column]` order.
    pub fn outputs(&self) -> usize {
        self.channels * self.sub * self.sub
    }
}

/// The whole actor configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorConfig {
    /// Vision tower and decoder (its `vocab_size` is at least the action vocabulary's `len()`; Qwen pads it).
    pub vlm: Qwen3VlConfig,
    /// The BEV encoder.
    pub bev: BevConfig,
    /// Action-token layout.
    pub vocab: Vocabulary,
    /// Ablation mode.
    pub mode: BevMode,
    /// Ego-state encoding.
    pub ego: EgoEncoding,
    /// Front image size `(width, height)` for the vision tower (multiples of patch × merge).
    pub front_size: (u32, u32),
    /// Cameras the BEV encoder reads, in order (their images and calibrations are passed in this order).
    pub bev_cameras: Vec<CameraName>,
    /// The BEV semantic head (`None`: none; it needs a BEV branch).
    pub bev_semantic: Option<BevSemantic>,
}

impl ActorConfig {
    /// Camera tokens of the front image.
    pub fn camera_tokens(&self) -> usize {
        let [_, h, w] = self.camera_grid();
        h * w / (self.vlm.vision.spatial_merge_size * self.vlm.vision.spatial_merge_size)
    }

    /// The front image's patch grid `(1, H/P, W/P)`.
    pub fn camera_grid(&self) -> [usize; 3] {
        let p = self.vlm.vision.patch_size;
        [1, self.front_size.1 as usize / p, self.front_size.0 as usize / p]
    }

    /// BEV tokens (`H*W/4`; 0 without BEV tokens).
    pub fn bev_tokens(&self) -> usize {
        if self.mode.has_bev_tokens() {
            self.bev.bev_h * self.bev.bev_w / 4
        } else {
            0
        }
    }

    /// Decoder layers that receive DeepStack memory (one per vision tap, after layers 0, 1, …).
    pub fn deepstack_layers(&self) -> Vec<usize> {
        (0..self.vlm.vision.deepstack_visual_indexes.len()).collect()
    }

    /// Checks that the parts fit together.
    pub fn validate(&self) -> Result<()> {
        self.vlm.validate()?;
        self.bev.validate()?;
        self.vocab.validate().map_err(|e| ModelError::invalid_config("vocab", e.to_string()))?;
        if self.vocab.len() as usize > self.vlm.text.vocab_size {
            return Err(ModelError::invalid_config(
                "text_config.vocab_size",
                format!(
                    "decoder vocab_size {} is smaller than the action vocabulary's length {}",
                    self.vlm.text.vocab_size,
                    self.vocab.len()
                ),
            ));
        }
        let unit = (self.vlm.vision.patch_size * self.vlm.vision.spatial_merge_size) as u32;
        if !self.front_size.0.is_multiple_of(unit) || !self.front_size.1.is_multiple_of(unit) || self.front_size.0 == 0
        {
            let message = format!("front size {:?} is not a multiple of {unit}", self.front_size);
            return Err(ModelError::invalid_config("front_size", message));
        }
        if self.bev_cameras.len() != self.bev.cameras {
            let message = format!("{} BEV cameras named, the encoder has {}", self.bev_cameras.len(), self.bev.cameras);
            return Err(ModelError::invalid_config("bev_cameras", message));
        }
        if let Some(h) = self.bev_semantic {
            if !self.mode.has_bev_tokens() || h.channels == 0 || h.sub == 0 {
                let message = format!(
                    "bev_semantic: a BEV semantic head of {} channels at {} pixels per cell needs a BEV branch and both > 0",
                    h.channels, h.sub
                );
                return Err(ModelError::invalid_config("bev_semantic", message));
            }
        }
        if self.vlm.text.num_hidden_layers < self.deepstack_layers().len() {
            return Err(ModelError::invalid_config(
                "vision_config.deepstack_visual_indexes",
                "more DeepStack taps than decoder layers",
            ));
        }
        Ok(())
    }
}
