//! The run configurations of stage 1 (`sft.toml`) and stage 2 (`rft.toml`): every setting of a run, with the
//! paper's numbers as defaults where it fixes them (§3.3, §3.4, §4) and measured defaults for the from-scratch
//! CPU presets.

use serde::{Deserialize, Serialize};

use crate::error::TrainError;
use crate::schedule::Schedule;

/// The camera-token MSE of Table VI: off, unmasked (row e) or masked (row f, the paper's `L_mask`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MseMode {
    /// No camera-token alignment.
    Off,
    /// Every camera token weighs 1.
    Unmasked,
    /// The paper's mask weights `w_k` (τ, γ).
    Masked,
}

/// The scale `L_mask` compares camera tokens at.
///
/// The decoder reads each camera token through a per-position RMSNorm, so a token's length carries nothing the
/// decoder uses; the raw MSE of the paper's formula then has a free minimiser in a vision tower trained from
/// scratch: shrinking every token shrinks `L_mask` quadratically at no cost to the action loss (measured: the
/// raw loss fell 4.7 → 0.09 in 200 steps while its ratio to the tokens' spread stayed at 3–5, and the directions'
/// spread fell 0.33 → 0.0001: one output whatever the image). Comparing directions closes that route; the
/// constant solution is still reached later (the directions' spread near 0.001 after ~600 steps), so this
/// delays the collapse rather than preventing it. The paper's tower is pretrained and frozen in stage 1, where
/// neither route opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TokenNorm {
    /// `z` as the merger writes it (the paper's formula).
    Raw,
    /// `z/‖z‖`: `‖ẑ_r − ẑ_m‖² = 2 − 2 cos(z_r, z_m)`, in [0, 4] whatever the tokens' scale.
    Unit,
}

/// Which parameters `L_mask`'s gradient trains.
///
/// The paper's stage 1 starts from a pretrained vision tower and trains the projection (§3.3); a from-scratch
/// tower under `L_mask` can meet it by mapping every image to one output (see [`TokenNorm`]). With `merger`
/// the tower learns from the action losses alone and `L_mask` trains the merger that projects its output into
/// the decoder: the values of every term are the same as with `all`, only where `L_mask`'s gradient goes differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskGrad {
    /// Tower and merger (the formula with the tower trainable).
    All,
    /// The merger only (the tower's output is detached in `L_mask`).
    Merger,
}

/// Where BEV information enters the decoder (Table VI rows a–c).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BevSwitch {
    /// No BEV branch.
    None,
    /// BEV tokens in the input only.
    Tokens,
    /// BEV tokens and BEV DeepStack (the paper's default).
    Deepstack,
}

/// The terms of `L_SFT` and their switches (paper §3.3; Table VI rows d–g).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// λ_meta, the weight of CE_m (1.0).
    pub lambda_meta: f64,
    /// λ_mask (0.02).
    pub lambda_mask: f64,
    /// λ_attn (0.02).
    pub lambda_attn: f64,
    /// τ of the mask weights (0.2).
    pub tau: f64,
    /// γ of the mask weights (2).
    pub gamma: f64,
    /// T_a, the sharpening temperature of the attention distributions. The paper gives no value; 0.5 (< 1
    /// sharpens) is a choice, not tuned.
    pub t_attn: f64,
    /// Decoder layers of `L_attn` ({0, 1, 2}; layers the decoder does not have are skipped).
    pub attn_layers: Vec<usize>,
    /// The paired pass with the rasterized teacher image (Table VI "RI"): adds CE_m.
    pub raster_images: bool,
    /// The camera-token MSE (needs `raster_images`).
    pub mse: MseMode,
    /// What `L_mask` compares: the tokens as the merger writes them, or their directions.
    pub token_norm: TokenNorm,
    /// Which parameters `L_mask` trains.
    pub mask_grad: MaskGrad,
    /// The action-to-vision attention distillation (needs `raster_images`).
    pub attn_distill: bool,
    /// λ_bev, the weight of `L_bev` (0: off, no head): the BEV semantic auxiliary loss, a per-pixel binary
    /// cross-entropy of a linear head on the BEV map against the current frame's semantic raster (drivable area,
    /// lane centre lines, boundaries, crosswalks, vehicles, pedestrians, red-light connectors;
    /// [`crate::bev_target`]). Not a term of the paper's `L_SFT`: the paper's BEV encoder (BEVFormer, supplementary
    /// "Details of the BEV encoder") comes pretrained on perception and is frozen in stage 1, and this term is that
    /// supervision for a BEV encoder trained from scratch.
    pub lambda_bev: f64,
    /// Raster pixels per BEV cell along each side for `L_bev` (4: 1 m pixels on the `small` preset's 4 m cells).
    pub bev_px_per_cell: usize,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            lambda_meta: 1.0,
            lambda_mask: 0.02,
            lambda_attn: 0.02,
            tau: 0.2,
            gamma: 2.0,
            t_attn: 0.5,
            attn_layers: vec![0, 1, 2],
            raster_images: true,
            mse: MseMode::Masked,
            token_norm: TokenNorm::Unit,
            mask_grad: MaskGrad::All,
            attn_distill: true,
            lambda_bev: 0.0,
            bev_px_per_cell: 4,
        }
    }
}

/// AdamW's settings and gradient clipping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// β₁.
    pub beta_1: f64,
    /// β₂.
    pub beta_2: f64,
    /// ε. 1e-8: burn's default 1e-5 is large next to the gradients of a 0.02-scale network and slowed the
    /// `small` preset's learning (held-out ADE after 330 steps 0.99 m against 0.83 m).
    pub epsilon: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Per-tensor gradient-norm clipping (0: none).
    pub clip: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig { beta_1: 0.9, beta_2: 0.999, epsilon: 1e-8, weight_decay: 1e-4, clip: 1.0 }
    }
}

/// When the run stops.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Budget {
    /// Optimiser steps.
    Steps(u64),
    /// Wall-clock minutes of optimisation over all resumes (set-up excluded).
    Minutes(f64),
    /// Passes over the training samples.
    Epochs(f64),
}

impl Budget {
    /// Checks the budget; the error names `budget.steps`, `budget.minutes` or `budget.epochs`.
    pub fn validate(&self) -> Result<(), TrainError> {
        match *self {
            Budget::Steps(0) => Err(TrainError::setting("budget.steps", 0, "at least 1")),
            Budget::Minutes(m) if !(m.is_finite() && m > 0.0) => {
                Err(TrainError::setting("budget.minutes", m, "a finite value > 0"))
            }
            Budget::Epochs(e) if !(e.is_finite() && e > 0.0) => {
                Err(TrainError::setting("budget.epochs", e, "a finite value > 0"))
            }
            _ => Ok(()),
        }
    }
}

/// The action codebook's size when the run fits it on its train split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CodebookConfig {
    /// Scale tokens (N).
    pub scales: usize,
    /// Code tokens (K).
    pub codes: usize,
}

impl Default for CodebookConfig {
    fn default() -> Self {
        // The from-scratch presets' size: the paper preset's 64 scale levels (what extended comfort needs) with
        // fewer shapes. With 16 levels the expert's own round trip through the codebook kept EC in only 52–65 %
        // of held-out scenes (EC compares consecutive frames' plans, and coarse speed levels make them differ)
        // and cost 0.04–0.06 EPDMS; 64 levels keep EC where the expert has it (97–100 %) at
        // ADE ~0.04 m (16-log worlds, seeds 1 and 2, val and test splits). 256 shapes scored the same (world 2 val).
        CodebookConfig { scales: 64, codes: 64 }
    }
}

/// Checkpoint cadence and retention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckpointConfig {
    /// A checkpoint every this many steps (the last step always gets one).
    pub every_steps: u64,
    /// The newest checkpoints kept.
    pub keep_last: usize,
    /// Checkpoints at multiples of this step are kept too (0: none); the critic samples from checkpoints
    /// spread over the run.
    pub keep_every: u64,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        CheckpointConfig { every_steps: 100, keep_last: 2, keep_every: 500 }
    }
}

/// Which scenes train and validate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// The training split.
    pub split: String,
    /// The validation split (`None`: no validation).
    pub val_split: Option<String>,
    /// At most this many validation scenes (every k-th, evenly spread).
    pub val_max: usize,
    /// Every `stride`-th training scene.
    pub stride: usize,
    /// Balanced sampling: each epoch draws its samples (with replacement) with weights inverse to the size of
    /// their stratum (driving command × first perception situation), so that rare commands and situations are
    /// seen as often as common ones. Off: every sample once per epoch, in a seeded shuffle.
    pub balanced: bool,
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig { split: "train".into(), val_split: Some("val".into()), val_max: 64, stride: 1, balanced: false }
    }
}

/// Which parameters stage 1 trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Trainable {
    /// Every parameter (the from-scratch presets: nothing is pretrained).
    #[default]
    All,
    /// As the paper's stage 1 (§3.1, "Training Pipeline"): the vision tower's blocks and the BEV encoder frozen; the language-model
    /// decoder, the token embedding and head, and the projections into the decoder (camera merger and its
    /// DeepStack mergers, the BEV merger and BEV DeepStack projections, the ego embedding) trained.
    Paper,
}

/// Where the actor's weights come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct InitConfig {
    /// A Hugging Face Qwen3-VL checkpoint directory (`config.json`, safetensors, `tokenizer.json`): the vision
    /// tower and the decoder start from it, with the action tokens appended to its vocabulary; the preset gives
    /// the rest (BEV encoder, image sizes, cameras). Required by `paper`; `None`: from scratch.
    pub vlm: Option<std::path::PathBuf>,
    /// Which parameters are trained.
    pub trainable: Trainable,
}

/// The whole stage-1 configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SftConfig {
    /// Actor preset: `tiny`, `small` (from scratch) or `paper` (Qwen3-VL weights).
    pub preset: String,
    /// Seed of the initial weights, the sample order and the codebook fit.
    pub seed: u64,
    /// Samples per optimiser step (a paired sample is two batch rows).
    pub batch: usize,
    /// Data-parallel training threads, each with its own replica of the actor (0: one per core, at most one
    /// per sample).
    pub workers: usize,
    /// When to stop.
    pub budget: Budget,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// The optimiser.
    #[serde(default)]
    pub optim: OptimConfig,
    /// The loss.
    #[serde(default)]
    pub loss: LossConfig,
    /// Where BEV enters the decoder.
    pub bev: BevSwitch,
    /// The fitted codebook's size (ignored with `--codebook DIR`).
    #[serde(default)]
    pub codebook: CodebookConfig,
    /// Checkpoints.
    #[serde(default)]
    pub checkpoint: CheckpointConfig,
    /// Data.
    #[serde(default)]
    pub data: DataConfig,
    /// Initial weights and the trained set.
    #[serde(default)]
    pub init: InitConfig,
}

impl SftConfig {
    /// The defaults of a preset: the paper's recipe for `paper` (lr 1e-4, warm-up ratio 0.03, 4 epochs, one
    /// paired sample per step), and for the from-scratch presets the recipe measured on the CPU (lr 2e-3, 4
    /// samples per step, 15 minutes).
    pub fn for_preset(preset: &str) -> SftConfig {
        let paper = preset == "paper";
        SftConfig {
            preset: preset.to_string(),
            seed: 7,
            batch: if paper { 1 } else { 4 },
            workers: 0,
            budget: if paper { Budget::Epochs(4.0) } else { Budget::Minutes(15.0) },
            schedule: if paper {
                Schedule { lr: 1e-4, warmup_ratio: 0.03, final_ratio: 0.0 }
            } else {
                Schedule { lr: 2e-3, warmup_ratio: 0.03, final_ratio: 0.1 }
            },
            optim: OptimConfig::default(),
            loss: LossConfig::default(),
            bev: BevSwitch::Deepstack,
            codebook: if paper { CodebookConfig { scales: 64, codes: 256 } } else { CodebookConfig::default() },
            checkpoint: CheckpointConfig::default(),
            data: DataConfig::default(),
            init: InitConfig { vlm: None, trainable: if paper { Trainable::Paper } else { Trainable::All } },
        }
    }

    /// Checks the settings; the error names the setting and what was expected.
    pub fn validate(&self) -> Result<(), TrainError> {
        self.schedule.validate()?;
        if self.batch == 0 {
            return Err(TrainError::setting("batch", 0, "at least 1 sample per step"));
        }
        self.budget.validate()?;
        let l = &self.loss;
        if !l.raster_images && (l.mse != MseMode::Off || l.attn_distill) {
            return Err(TrainError::Settings {
                settings: vec!["loss.mse", "loss.attn_distill", "loss.raster_images"],
                message: "loss.mse and loss.attn_distill align the real pass with the teacher pass: they need \
                          loss.raster_images = true"
                    .into(),
            });
        }
        if !(l.tau > 0.0 && l.gamma >= 0.0 && l.t_attn > 0.0) {
            return Err(TrainError::Settings {
                settings: vec!["loss.tau", "loss.t_attn", "loss.gamma"],
                message: format!(
                    "loss.tau {} and loss.t_attn {} must be > 0, loss.gamma {} >= 0",
                    l.tau, l.t_attn, l.gamma
                ),
            });
        }
        if l.lambda_bev > 0.0 && self.bev == BevSwitch::None {
            return Err(TrainError::Settings {
                settings: vec!["loss.lambda_bev", "bev"],
                message: "loss.lambda_bev > 0 supervises the BEV encoder: it needs bev = \"tokens\" or \"deepstack\""
                    .into(),
            });
        }
        if l.bev_px_per_cell == 0 {
            return Err(TrainError::setting("loss.bev_px_per_cell", 0, "at least 1"));
        }
        for (name, v) in [
            ("loss.lambda_meta", l.lambda_meta),
            ("loss.lambda_mask", l.lambda_mask),
            ("loss.lambda_attn", l.lambda_attn),
            ("loss.lambda_bev", l.lambda_bev),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrainError::setting(name, v, "a finite value >= 0"));
            }
        }
        if self.checkpoint.every_steps == 0 {
            return Err(TrainError::setting("checkpoint.every_steps", 0, "at least 1"));
        }
        if self.data.stride == 0 {
            return Err(TrainError::setting("data.stride", 0, "at least 1"));
        }
        if !(self.optim.epsilon > 0.0 && self.optim.clip >= 0.0 && self.optim.weight_decay >= 0.0) {
            return Err(TrainError::Settings {
                settings: vec!["optim.epsilon", "optim.clip", "optim.weight_decay"],
                message: "optim.epsilon must be > 0, optim.clip and optim.weight_decay >= 0".into(),
            });
        }
        Ok(())
    }
}

/// Which parameters stage 2 trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RftTrainable {
    /// The language-model decoder (its layers, token embedding and head): the projectors into it (camera merger
    /// and its DeepStack mergers, BEV merger and BEV DeepStack projections, ego embedding) and the encoders
    /// frozen, as the paper's stage 2 (supplementary S2: "projectors frozen").
    #[default]
    Decoder,
    /// Every parameter.
    All,
}

/// Stage 2's data: which scenes sample observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RftDataConfig {
    /// The training split.
    pub split: String,
    /// Every `stride`-th training scene.
    pub stride: usize,
}

impl Default for RftDataConfig {
    fn default() -> Self {
        RftDataConfig { split: "train".into(), stride: 1 }
    }
}

/// The whole stage-2 configuration (paper §3.4, supplementary "Details of Reinforcement Fine-Tuning").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RftConfig {
    /// Seed of the observation order and of the sampling streams.
    pub seed: u64,
    /// Observations per optimiser step.
    pub batch: usize,
    /// K, the sampled candidates per observation (the group of the advantage; the paper's 3).
    pub group: usize,
    /// Data-parallel training threads (0: one per core, at most one per observation).
    pub workers: usize,
    /// When to stop.
    pub budget: Budget,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// The optimiser.
    #[serde(default)]
    pub optim: OptimConfig,
    /// Sampling temperature of the candidates (the log-probabilities of the ratio and the KL are taken at it).
    pub temperature: f64,
    /// Grammar-masked sampling (off, the paper's: the whole vocabulary, so that the format reward means
    /// something; the log-probabilities then are those of the unmasked softmax).
    pub grammar: bool,
    /// ε_c of the clipped surrogate (0.18).
    pub clip_range: f64,
    /// β of the k3 KL to the frozen reference (0.02).
    pub kl_beta: f64,
    /// ε of the advantage's denominator.
    pub advantage_eps: f64,
    /// The reward's terms (Tables S1, S2).
    #[serde(default)]
    pub reward: crate::grpo::RewardConfig,
    /// Which parameters train.
    #[serde(default)]
    pub trainable: RftTrainable,
    /// Checkpoints.
    #[serde(default)]
    pub checkpoint: CheckpointConfig,
    /// Data.
    #[serde(default)]
    pub data: RftDataConfig,
}

impl RftConfig {
    /// The defaults for an actor of `preset`: the paper's recipe for `paper` (lr 2e-6, constant after a short
    /// warm-up, one epoch), and for the from-scratch presets the one measured on the CPU (10 minutes at
    /// [`SMALL_RFT_LR`]).
    pub fn for_preset(preset: &str) -> RftConfig {
        let paper = preset == "paper";
        RftConfig {
            seed: 7,
            batch: if paper { 1 } else { 4 },
            group: 3,
            workers: 0,
            budget: if paper { Budget::Epochs(1.0) } else { Budget::Minutes(10.0) },
            schedule: if paper {
                Schedule { lr: 2e-6, warmup_ratio: 0.03, final_ratio: 1.0 }
            } else {
                Schedule { lr: SMALL_RFT_LR, warmup_ratio: 0.03, final_ratio: 1.0 }
            },
            // No weight decay: it would pull the policy towards zero, away from the stage-1 solution the KL keeps
            // it near.
            optim: OptimConfig { weight_decay: 0.0, ..OptimConfig::default() },
            temperature: 1.0,
            grammar: false,
            clip_range: crate::grpo::CLIP_RANGE,
            kl_beta: crate::grpo::KL_BETA,
            advantage_eps: crate::grpo::ADVANTAGE_EPS,
            reward: crate::grpo::RewardConfig::default(),
            trainable: RftTrainable::Decoder,
            checkpoint: CheckpointConfig { every_steps: 50, ..CheckpointConfig::default() },
            data: RftDataConfig::default(),
        }
    }

    /// Checks the settings; the error names the setting and what was expected.
    pub fn validate(&self) -> Result<(), TrainError> {
        self.schedule.validate()?;
        if self.batch == 0 {
            return Err(TrainError::setting("batch", 0, "at least 1 observation per step"));
        }
        if self.group < 2 {
            return Err(TrainError::setting("group", self.group, "at least 2 candidates (an advantage needs a group)"));
        }
        self.budget.validate()?;
        for (name, v, ok) in [
            ("temperature", self.temperature, self.temperature > 0.0),
            ("clip_range", self.clip_range, self.clip_range > 0.0 && self.clip_range < 1.0),
            ("kl_beta", self.kl_beta, self.kl_beta >= 0.0),
            ("advantage_eps", self.advantage_eps, self.advantage_eps > 0.0),
            ("reward.alpha_fmt", self.reward.alpha_fmt, self.reward.alpha_fmt >= 0.0),
        ] {
            if !(v.is_finite() && ok) {
                let want = match name {
                    "clip_range" => "a value in (0, 1)",
                    "kl_beta" | "reward.alpha_fmt" => "a finite value >= 0",
                    _ => "a finite value > 0",
                };
                return Err(TrainError::setting(name, v, want));
            }
        }
        if self.checkpoint.every_steps == 0 {
            return Err(TrainError::setting("checkpoint.every_steps", 0, "at least 1"));
        }
        if self.data.stride == 0 {
            return Err(TrainError::setting("data.stride", 0, "at least 1"));
        }
        if !(self.optim.epsilon > 0.0 && self.optim.clip >= 0.0 && self.optim.weight_decay >= 0.0) {
            return Err(TrainError::Settings {
                settings: vec!["optim.epsilon", "optim.clip", "optim.weight_decay"],
                message: "optim.epsilon must be > 0, optim.clip and optim.weight_decay >= 0".into(),
            });
        }
        Ok(())
    }
}

/// Stage 2's peak learning rate for the from-scratch presets, measured on the `small` preset (16-log world, seed 1,
/// from 10-minute stage-1 runs, `eval --k 3 --sample` on the test split; the README's stage-2 section has the
/// tables): at 5e-5 the KL to the reference passes a nat within 2 minutes and extended comfort collapses (EC 0.63
/// to 0.22); over 10-minute runs on 3 seeds, 1e-5 raised the sampled driving reward most (0.67 to 0.89) but lost
/// 0.18 EP and 0.21 EC, while 3e-6 (near the paper's 2e-6 for its 4B model) raised the best-of-3 oracle more (0.70
/// to 0.83) and kept more of both (EP -0.08, EC -0.09).
pub const SMALL_RFT_LR: f64 = 3e-6;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_settings_are_errors_naming_the_setting() {
        let ok = SftConfig::for_preset("tiny");
        assert!(ok.validate().is_ok());
        let e = SftConfig { batch: 0, ..ok.clone() }.validate().unwrap_err();
        assert!(matches!(e, TrainError::Setting { setting: "batch", .. }), "{e:?}");
        assert_eq!(e.to_string(), "batch is 0, expected at least 1 sample per step");
        let e = SftConfig { budget: Budget::Minutes(f64::NAN), ..ok.clone() }.validate().unwrap_err();
        assert_eq!(e.to_string(), "budget.minutes is NaN, expected a finite value > 0");
        let mut bad = ok.clone();
        bad.loss.lambda_mask = -1.0;
        assert_eq!(bad.validate().unwrap_err().to_string(), "loss.lambda_mask is -1, expected a finite value >= 0");
        let mut bad = ok.clone();
        bad.optim.epsilon = 0.0;
        let e = bad.validate().unwrap_err();
        assert!(matches!(&e, TrainError::Settings { settings, .. } if settings.contains(&"optim.epsilon")), "{e:?}");
        let mut bad = ok;
        bad.schedule.lr = 0.0;
        assert_eq!(bad.validate().unwrap_err().to_string(), "schedule.lr is 0, expected a finite value > 0");
    }
}
