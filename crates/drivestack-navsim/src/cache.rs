//! Metric caches from NAVSIM scenes (navsim's `MetricCacheProcessor`, PDMS.md §7), built with
//! `drivestack_pdm`'s [`MetricCache::from_scene`] on the scene crate's [`Scene`], and the incremental, parallel
//! cache directory writer behind `drivestack navsim cache`.
//!
//! navsim's v2 metric cache observes the agents for 4 s (41 states at 10 Hz, from the current frame and the next
//! 8 frames), so the scene handed to `from_scene` keeps 8 future frames even when it has 10 (navtest).
//!
//! Incremental caching: each `<token>.json` has a sidecar `<token>.inputs` holding the SHA-256 of the inputs
//! (the scene file, the map file, and this crate's cache format version); a token whose sidecar matches is
//! skipped.

use crate::error::{NavsimError, Result};
use drivestack_pdm::MetricCache;
use drivestack_scene::dataset::Dataset;
use drivestack_scene::{Map, Scene};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Future frames navsim's v2 metric cache observes (4 s at 2 Hz).
pub const CACHE_FUTURE_FRAMES: usize = 8;
/// Changes whenever the cache content for the same inputs changes (part of the input hash).
pub const CACHE_BUILDER_VERSION: &str = "drivestack-navsim-cache-1";

/// The metric cache of a scene (see the module doc). `scene.frames` must hold the history, the current frame
/// and at least 8 future frames.
pub fn build_metric_cache(scene: &Scene, map: &Map) -> Result<MetricCache> {
    let keep = (scene.num_history_frames + CACHE_FUTURE_FRAMES).min(scene.frames.len());
    let mut s = scene.clone();
    s.frames.truncate(keep);
    s.num_future_frames = s.num_future_frames.min(CACHE_FUTURE_FRAMES);
    Ok(MetricCache::from_scene(&s, map)?)
}

/// Maps loaded once per name: the map and its JSON bytes (part of the input hash).
type MapCache = std::sync::Mutex<std::collections::BTreeMap<String, std::sync::Arc<(Map, Vec<u8>)>>>;

/// What [`cache_dataset`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CacheSummary {
    pub built: usize,
    pub skipped: usize,
    pub failed: usize,
}

/// One token that could not be cached.
#[derive(Debug)]
pub struct CacheFailure {
    pub token: String,
    pub error: NavsimError,
}

fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| NavsimError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| NavsimError::io(path, e))
}

/// Builds `out/<token>.json` for every scene of a dataset, in parallel, skipping tokens whose inputs are
/// unchanged. `progress` is called once per finished token (from worker threads). Failures are collected, not
/// fatal: the others are still written.
pub fn cache_dataset(
    dataset_dir: &Path,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<(CacheSummary, Vec<CacheFailure>)> {
    let ds = Dataset::open(dataset_dir)?;
    std::fs::create_dir_all(out).map_err(|e| NavsimError::io(out, e))?;
    let tokens: Vec<String> = ds.scene_tokens(None)?.into_iter().map(String::from).collect();
    let maps: MapCache = Default::default();
    let map_of = |name: &str| -> Result<std::sync::Arc<(Map, Vec<u8>)>> {
        if let Some(m) = maps.lock().expect("map cache lock").get(name) {
            return Ok(m.clone());
        }
        let layers = ds.load_map(name)?;
        let bytes = serde_json::to_vec(&layers)
            .map_err(|e| NavsimError::Cache { path: dataset_dir.to_path_buf(), message: format!("map {name}: {e}") })?;
        let m = std::sync::Arc::new((Map::new(layers), bytes));
        maps.lock().expect("map cache lock").insert(name.to_string(), m.clone());
        Ok(m)
    };
    let (built, skipped) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let failures: Vec<CacheFailure> = tokens
        .par_iter()
        .filter_map(|token| {
            let r = (|| -> Result<bool> {
                let scene_path: PathBuf = ds.scene_path(token).ok_or_else(|| NavsimError::Scene {
                    token: token.clone(),
                    message: "not in the dataset manifest".into(),
                })?;
                let scene_bytes = std::fs::read(&scene_path).map_err(|e| NavsimError::io(&scene_path, e))?;
                let scene = ds.scene(token)?;
                let map = map_of(&scene.map_name)?;
                let hash = sha256_hex(&[CACHE_BUILDER_VERSION.as_bytes(), &scene_bytes, &map.1]);
                let json_path = out.join(format!("{token}.json"));
                let sidecar = out.join(format!("{token}.inputs"));
                if json_path.is_file() && std::fs::read_to_string(&sidecar).is_ok_and(|h| h.trim() == hash) {
                    return Ok(false);
                }
                let cache = build_metric_cache(&scene, &map.0)?;
                let json = serde_json::to_vec(&cache)
                    .map_err(|e| NavsimError::Cache { path: json_path.clone(), message: e.to_string() })?;
                write_atomic(&json_path, &json)?;
                write_atomic(&sidecar, format!("{hash}\n").as_bytes())?;
                Ok(true)
            })();
            progress();
            match r {
                Ok(true) => {
                    built.fetch_add(1, Ordering::Relaxed);
                    None
                }
                Ok(false) => {
                    skipped.fetch_add(1, Ordering::Relaxed);
                    None
                }
                Err(error) => Some(CacheFailure { token: token.clone(), error }),
            }
        })
        .collect();
    let summary = CacheSummary { built: built.into_inner(), skipped: skipped.into_inner(), failed: failures.len() };
    Ok((summary, failures))
}
