//! The model crate's integration tests, in one binary so that burn is linked once (each separate test binary
//! was about half a gigabyte of debug build and a link of its own).

mod actor_batch;
mod actor_bev;
mod actor_checkpoint;
mod actor_forward;
mod actor_overfit;
mod actor_presets;
mod actor_projection;
mod actor_sampler;
mod actor_sca;
mod actor_scene;
mod bench_small;
mod checkpoints;
mod common;
mod critic_heads;
mod generation;
mod inspect;
mod parity;
mod preprocess;
