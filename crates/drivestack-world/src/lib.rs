//! # drivestack-world
//!
//! Synthetic NAVSIM-like driving logs. A world is made of:
//!
//! - maps from the procedural road-network generator ([`roadnet`]): nuPlan's layers, signal plans, crosswalks,
//!   sidewalks, parking and shoulder spots;
//! - a 10 Hz traffic simulation: vehicles on lane paths with IDM, lane changes with gap checks, red lights and
//!   yielding through connector claims; cyclists in the rightmost lane; pedestrians on sidewalks and crosswalks;
//!   parked cars, cones, barriers and signs;
//! - the ego, driven through the [`EgoDriver`] trait along a route over 1–3 intersections: by default
//!   [`PdmClosedExpert`] (navsim's PDM-Closed, replanning at 2 Hz within the rule-based layer's stop/go
//!   decisions), or [`RuleBasedExpert`] alone (`expert = "rule-based"`);
//! - situations staged near the ego ([`events`], rates in [`EventConfig`]): double-parked cars and barriers
//!   blocking its lane, slow cyclists, lead vehicles braking hard, cut-ins, pedestrians stepping out away from
//!   crosswalks; the expert passes what blocks its lane, yields permissive lefts to oncoming traffic and
//!   waits only for walkers in its path;
//! - 2 Hz frames cut into NAVSIM scenes (4 history frames, 10 future frames as in navtest, of which the
//!   trajectory is the first 8; `num_future_frames = 8` cuts 4 s scenes), with driving commands, situation
//!   tags (`Situation::PERCEPTION`: the ones only perception solves) and the camera rig, split by log into
//!   train / val / test;
//! - the navtest-style scene filter ([`filter`], [`apply_filter`], settings in [`FilterConfig`]): drops
//!   scenes constant velocity already solves and expert label errors, caps the stationary share.
//!
//! Entry points: [`generate_world`] (rayon over logs) and [`generate_log`]; [`write_world_with`] to write a world
//! as a dataset with images; [`summarize`] for statistics;
//! [`WorldConfig`] for the TOML configuration. Every output is a pure function of the config and the seed (the
//! thread count does not matter).
//!
//! ```no_run
//! use drivestack_world::{generate_world, summarize, WorldConfig};
//! let cfg = WorldConfig::from_toml("log_duration_s = 30.0\n").expect("valid config");
//! let world = generate_world(&cfg, 42, 10, |done| eprintln!("{done} logs done")).expect("generates");
//! // world.maps: one MapLayers per map (stored once); world.logs[i].scenes: NAVSIM scenes of log i;
//! // world.splits: log names per split; world.violations(): the 10 Hz safety counters summed over logs.
//! println!("{}", summarize(world.scenes()));
//! ```
//!
//! Public API:
//! - [`WorldConfig`] (+ [`TrafficConfig`], [`SplitConfig`], the generator's [`roadnet::MapConfig`]):
//!   `Default` (documented defaults), `from_toml`, `to_toml`, `validate` ([`ConfigError`] names the key);
//! - [`generate_world`]`(cfg, seed, logs, progress) -> Result<World, WorldError>`; [`World`] `{ maps, logs,
//!   splits }`; [`GeneratedLog`] `{ log_name, map_name, map_index, frames, scenes, violations }`; [`Splits`];
//! - [`generate_log`]`(cfg, seed, log_index)` (generates its own map; same bytes as inside a world);
//!   [`generate::generate_map`], [`generate::sim_map`], [`generate::simulate_log`], [`generate::split_logs`],
//!   [`map_name`], [`log_name`];
//! - [`apply_filter`]`(&mut world, cfg, seed) -> FilterReport` (also kept in [`World::filter`]);
//!   [`GeneratedLog::events`] counts the staged situations ([`EventCounts`]);
//! - [`summarize`]`(scenes) -> WorldStats` with a `Display` table;
//! - the ego: [`EgoDriver`] (`step(&WorldView, dt) -> EgoState`), [`WorldView`], [`EgoState`],
//!   [`RuleBasedExpert`], [`PdmClosedExpert`] (+ [`PdmExpertStats`]), chosen by [`ExpertKind`]; the map the driver sees: [`SimMap`] (lane graph as pieces, connector conflicts, lights,
//!   crosswalks) built from a [`MapInput`] with a [`SignalTiming`];
//! - [`Violations`]: ego collisions, ego off-drivable steps, ego red-light entries, agent collisions.
//! - the scene filter: [`apply_filter`]`(&mut world, cfg, seed) -> FilterReport` (recorded in `world.filter`);
//! - writing a world as a dataset ([`dataset`]): [`write_world`]`(world, cfg, seed, dir, overwrite)` (no images)
//!   and [`write_world_with`]`(world, cfg, seed, dir, mode, images, progress) -> (Manifest, ImageCounts)` with
//!   photo-style sensor images and teacher renders per frame ([`ImageOptions`], [`ImageSet`], [`PhotoFormat`]),
//!   created or updated in place ([`WriteMode`]: an update keeps valid images and redoes missing or corrupt
//!   ones); [`dataset::photo_seed`] and [`dataset::log_weather`] (how each frame's photo is drawn).

pub mod config;
pub mod dataset;
pub mod ego;
pub mod events;
pub mod filter;
pub mod generate;
mod motion;
pub mod pdm_expert;
pub mod roadnet;
pub(crate) mod scenes;
mod sim;
pub mod simmap;
pub mod stats;
mod traffic;

pub use config::{
    ConfigError, EventConfig, ExpertKind, FilterConfig, FilterMetric, SplitConfig, TrafficConfig, WorldConfig,
};
pub use dataset::{
    write_world, write_world_with, ImageCounts, ImageOptions, ImageSet, PhotoFormat, WriteError, WriteMode,
    RESOLVED_CONFIG,
};
pub use ego::{EgoDriver, EgoState, RuleBasedExpert, WorldView};
pub use events::EventCounts;
pub use filter::{apply_filter, FilterReport, SplitFilterCounts};
pub use generate::{
    generate_log, generate_world, log_name, map_name, split_logs, GeneratedLog, Splits, World, WorldError,
};
pub use motion::{Body, EGO_ID};
pub use pdm_expert::{PdmClosedExpert, PdmExpertStats};
pub use sim::Violations;
pub use simmap::{MapInput, SignalTiming, SimMap};
pub use stats::{summarize, WorldStats};

#[cfg(test)]
mod tests;
