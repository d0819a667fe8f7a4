//! The BEVFormer-style BEV encoder (`E_bev`): backbone + FPN, spatial cross-attention over camera pillars,
//! temporal self-attention over the previous BEV, and the bilinear sampler they share.

pub mod backbone;
pub mod encoder;
pub mod sampler;
pub mod sca;
pub mod tsa;

pub use backbone::{Backbone, BackboneConfig};
pub use encoder::{BevConfig, BevEncoder, PreviousBev};
pub use sampler::bilinear_sample;
pub use sca::PillarProjection;
pub use tsa::{align_previous, BevGrid};
