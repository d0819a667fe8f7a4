//! # drivestack-navsim
//!
//! Readers for real NAVSIM data (PDMS.md §7–8) into DriveStack's types:
//!
//! - [`pickle`]: a small, safe pickle VM for OpenScene log pickles (numpy arrays included);
//! - [`log`]: OpenScene v1.1 logs → [`LogFrame`]s;
//! - [`scene`]: navsim's `SceneFilter` windows → [`NavsimScene`] (agent input, future / history trajectories)
//!   → the scene crate's `Scene`;
//! - [`gpkg`], [`tmerc`], [`map`]: nuPlan GeoPackage maps, re-projected to UTM as PROJ does → `MapLayers`;
//! - [`sensors`]: camera JPEGs loaded lazily;
//! - [`cache`]: metric caches (drivestack_pdm's `MetricCache`) from scenes, incrementally and in parallel;
//!   dataset import.

pub mod cache;
pub mod error;
pub mod gpkg;
pub mod import;
pub mod log;
pub mod map;
pub mod pickle;
pub mod plans;
pub mod scene;
pub mod sensors;
pub mod tmerc;

pub use error::{BlobError, NavsimError, Result};
pub use log::{read_log, LogFrame};
pub use map::{load_map, ProjectedMap};
pub use scene::{load_scenes, NavsimScene, SceneFilter};
pub use tmerc::TransverseMercator;
