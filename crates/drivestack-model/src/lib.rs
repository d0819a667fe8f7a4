//! DriveStack's model room: Qwen3-VL in burn, computing what Hugging Face's `Qwen3VLForConditionalGeneration`
//! computes (spec: `specs/QWEN3VL.md`; proven against the `qwen3vl-tiny` reference).
//!
//! * [`config`]: `config.json` in both rope dialects, presets.
//! * [`weights`]: safetensors (f32 / bf16) loading under canonical names, checked shapes, writing.
//! * [`positions`]: MRoPE position ids and rotary tables.
//! * [`vision`], [`text`], [`model`]: the tower, the decoder (with KV cache) and the whole model.
//!
//! Tensors live on a burn [`Device`](burn::tensor::Device) (`Device::flex()` on CPU; `Device::cuda(0)` with the
//! `cuda` feature): burn 0.22 carries the backend in the device, so the model code has no backend type parameter.

pub mod checkpoint;
pub mod config;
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
