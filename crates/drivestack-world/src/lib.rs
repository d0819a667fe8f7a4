//! # drivestack-world
//!
//! Synthetic NAVSIM-like driving logs. A world is made of:
//!
//! - maps from the procedural road-network generator ([`roadnet`]): nuPlan's layers, signal plans, crosswalks,
//!   sidewalks, parking and shoulder spots;
//! - a 10 Hz traffic simulation: vehicles on lane paths with IDM, lane changes with gap checks, red lights and
//!   yielding through connector claims; cyclists in the rightmost lane; pedestrians on sidewalks and crosswalks;
//!   parked cars, cones, barriers and signs;
//! - the ego, driven through the [`EgoDriver`] trait (first implementation: [`RuleBasedExpert`]) along a route
//!   over 1–3 intersections;
//! - 2 Hz frames cut into NAVSIM scenes (4 history frames, 8 future frames), with driving commands, situation
//!   tags and the camera rig, split by log into train / val / test.
//!
//! Entry points: [`generate_world`] (rayon over logs) and [`generate_log`]; [`summarize`] for statistics;
//! [`WorldConfig`] for the TOML configuration. Every output is a pure function of the config and the seed.

pub mod config;
pub mod ego;
pub mod generate;
mod motion;
pub mod roadnet;
pub(crate) mod scenes;
mod sim;
pub mod simmap;
pub mod stats;
mod traffic;

pub use config::{ConfigError, SplitConfig, TrafficConfig, WorldConfig};
pub use ego::{EgoDriver, EgoState, RuleBasedExpert, WorldView};
pub use generate::{generate_log, generate_world, log_name, map_name, GeneratedLog, Splits, World, WorldError};
pub use motion::{Body, EGO_ID};
pub use sim::Violations;
pub use simmap::{MapInput, SignalTiming, SimMap};
pub use stats::{summarize, WorldStats};

#[cfg(test)]
mod tests;
