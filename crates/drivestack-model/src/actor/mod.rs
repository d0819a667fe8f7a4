//! The DriveStack-VLA actor (paper §3.1–3.3, §3.5): Qwen3-VL with a BEVFormer-style BEV branch injected through
//! DeepStack, its prompt layout, presets and the latency bench.
//!
//! * [`bev`]: the BEV encoder (backbone + FPN, spatial cross-attention, temporal self-attention, sampler).
//! * [`projector`]: `P_bev`, PatchMerger-shaped projections of the BEV map.
//! * [`prompt`]: the sequence layout, the ego-state encodings and the from-scratch tokenizer.
//! * [`model`]: the [`Actor`], its forward pass with requested outputs, prefill and action decoding.
//! * [`config`], [`presets`]: configuration and the `tiny` / `small` / `paper` presets.
//! * [`bench`]: the Fig. S1 latency breakdown; [`passes`]: per-thread counts of encoder, prefill and decode passes.
//!
//! Partial, relative to BEVFormer and the paper:
//! * no CAN-bus MLP on the BEV queries (ego motion enters through the previous BEV's alignment, the ego state
//!   through the prompt); no dropout;
//! * the spatial cross-attention masks the points of anchors a camera does not see instead of rebatching the
//!   queries per camera (BEVFormer still samples a seen query's unseen anchors, mostly from zero padding);
//! * batch norm is folded into the convolutions and there is no loader for pretrained ResNet-50 / BEVFormer
//!   weights: the BEV branch always starts fresh (also when the Qwen3-VL part comes from a checkpoint);
//! * the from-scratch tokenizer splits on whitespace, so prompt newlines carry no token there (the Qwen tokenizer
//!   keeps them).

pub mod bench;
pub mod bev;
pub mod checkpoint;
pub mod config;
pub mod init;
pub mod model;
pub mod passes;
pub mod presets;
pub mod projector;
pub mod prompt;

pub use config::{ActorConfig, BevMode, BevSemantic};
pub use model::{
    action_cross_entropy, ActionDecoding, Actor, ActorOutput, ActorPrefix, ActorRequest, AttentionMap, BatchItem,
    ChwImage, Observation,
};
pub use prompt::{EgoEncoding, EgoState, PromptLayout, SpecialIds};
