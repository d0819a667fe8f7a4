//! DriveStack's model room: Qwen3-VL in burn, computing what Hugging Face's `Qwen3VLForConditionalGeneration`
//! computes (spec: `specs/QWEN3VL.md`; proven against the `qwen3vl-tiny` reference).
//!
//! * [`config`]: `config.json` in both rope dialects, presets.
//! * [`weights`]: safetensors (f32 / bf16) loading under canonical names, checked shapes, writing.
//! * [`positions`]: MRoPE position ids and rotary tables.
//! * [`vision`], [`text`], [`model`]: the tower, the decoder (with KV cache) and the whole model.
//! * [`actor`]: the DriveStack-VLA actor on top of it — a BEVFormer-style BEV encoder (backbone + FPN, spatial
//!   cross-attention over camera pillars, temporal self-attention, a differentiable bilinear sampler), `P_bev`
//!   projections, the prompt layout (command, ego state, front-camera tokens, BEV tokens with MRoPE positions,
//!   the 2S action tail), BEV DeepStack injection (`V_ℓ = [Z_cam_ℓ ; Z_bev_ℓ]`) with the Table VI ablation modes,
//!   requested outputs (action logits, hidden states + environment positions, attention maps, camera
//!   embeddings), the paired real/raster pass, prefill + constrained action decoding, the `tiny` / `small` /
//!   `paper` presets, Hugging Face checkpoint loading with fresh BEV parts, and `actor::bench::run`.
//! * [`critic`]: the self-critic's heads (§3.5) over the actor's environment tokens — the score head, the bounded
//!   refinement head, their losses and the inference gate.
//!
//! Training: make the weights on `cpu_device().autodiff()`, call [`actor::Actor::forward`] with targets, take
//! [`actor::action_cross_entropy`] and step a `burn::optim` optimizer (`AdamConfig::new().init()`).
//!
//! Tensors live on a burn [`Device`](burn::tensor::Device) (`Device::flex()` on CPU; `Device::cuda(0)` with the
//! `cuda` feature): burn 0.22 carries the backend in the device, so the model code has no backend type parameter.

pub mod actor;
pub mod checkpoint;
pub mod config;
pub mod critic;
pub mod error;
pub mod generate;
pub mod inspect;
pub mod layers;
pub mod model;
pub mod positions;
pub mod preprocess;
pub mod text;
pub mod tokenizer;
pub mod trace;
pub mod vision;
pub mod weights;

pub use burn;
pub use config::{Qwen3VlConfig, TextConfig, VisionConfig};
pub use error::{ModelError, Result};
pub use model::{ForwardOutput, ModelInputs, Qwen3Vl};
pub use text::KvCache;
pub use trace::Trace;
pub use weights::{HostTensor, StoreDtype, WeightMap};

/// The CPU device (burn's Flex backend).
pub fn cpu_device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}
