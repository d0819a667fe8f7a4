//! Metric caches from NAVSIM scenes (navsim's `MetricCacheProcessor`, PDMS.md §7), built with
//! `drivestack_pdm`'s [`MetricCache::from_scene`] on the scene crate's [`Scene`], and the incremental, parallel
//! cache directory writer behind `drivestack navsim cache`.
//!
//! navsim's v2 metric cache observes the agents for 4 s (41 states at 10 Hz, from the current frame and the next
//! 8 frames), so the scene handed to `from_scene` keeps 8 future frames even when it has 10 (navtest).
//!
//! Incremental caching: each `<token>.json` has a sidecar `<token>.inputs` holding the SHA-256 of the inputs
//! (the scene file, the digest of the map, this crate's cache format version [`CACHE_BUILDER_VERSION`] and
//! `drivestack_pdm`'s [`METRIC_CACHE_VERSION`]); a token whose sidecar matches is skipped.

use crate::error::{NavsimError, Result};
use drivestack_pdm::scene_cache::METRIC_CACHE_VERSION;
use drivestack_pdm::MetricCache;
use drivestack_scene::dataset::{atomic_write, Dataset};
use drivestack_scene::{Map, Scene};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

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

/// A map loaded once per name: the map and the SHA-256 of its JSON serialization (part of every input hash of
/// the scenes on it; hashed once per run, not once per token).
struct LoadedMap {
    map: Map,
    digest: [u8; 32],
}

/// Maps loaded once per name.
type MapCache = Mutex<BTreeMap<String, Arc<LoadedMap>>>;

/// What [`cache_dataset`] did.
#[derive(Debug, Default)]
pub struct CacheSummary {
    /// Tokens whose cache was (re)written.
    pub built: usize,
    /// Tokens whose inputs were unchanged.
    pub skipped: usize,
    /// Tokens that could not be cached, in the dataset's token order.
    pub failures: Vec<CacheFailure>,
}

impl CacheSummary {
    /// Number of tokens that could not be cached.
    pub fn failed(&self) -> usize {
        self.failures.len()
    }
}

/// One token that could not be cached.
#[derive(Debug)]
pub struct CacheFailure {
    pub token: String,
    pub error: NavsimError,
}

/// SHA-256 of the parts, each prefixed with its length (so that moving bytes between parts changes the hash).
fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The input hash of one token's cache: both version stamps (this crate's and `drivestack_pdm`'s), the scene
/// file's bytes and the digest of its map.
fn input_hash(scene_bytes: &[u8], map_digest: &[u8; 32]) -> String {
    sha256_hex(&[CACHE_BUILDER_VERSION.as_bytes(), METRIC_CACHE_VERSION.as_bytes(), scene_bytes, map_digest])
}

/// Builds `out/<token>.json` for every scene of a dataset, in parallel, skipping tokens whose inputs are
/// unchanged. `progress` is called once per finished token (from worker threads). Failures are collected, not
/// fatal: the others are still written.
pub fn cache_dataset(dataset_dir: &Path, out: &Path, progress: &(dyn Fn() + Sync)) -> Result<CacheSummary> {
    let ds = Dataset::open(dataset_dir)?;
    std::fs::create_dir_all(out).map_err(|e| NavsimError::io(out, e))?;
    let tokens: Vec<String> = ds.scene_tokens(None)?.into_iter().map(String::from).collect();
    let maps: MapCache = Default::default();
    let map_of = |name: &str| -> Result<Arc<LoadedMap>> {
        if let Some(m) = maps.lock().expect("map cache lock").get(name) {
            return Ok(m.clone());
        }
        let layers = ds.load_map(name)?;
        let bytes = serde_json::to_vec(&layers)
            .map_err(|e| NavsimError::Cache { path: dataset_dir.to_path_buf(), message: format!("map {name}: {e}") })?;
        let digest: [u8; 32] = Sha256::digest(&bytes).into();
        let m = Arc::new(LoadedMap { map: Map::new(layers), digest });
        maps.lock().expect("map cache lock").insert(name.to_string(), m.clone());
        Ok(m)
    };
    let (built, skipped) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let failures: Vec<CacheFailure> = tokens
        .par_iter()
        .filter_map(|token| {
            let r = (|| -> Result<bool> {
                let (scene, scene_bytes) = ds.scene_and_bytes(token)?;
                let map = map_of(&scene.map_name)?;
                let hash = input_hash(&scene_bytes, &map.digest);
                let json_path = out.join(format!("{token}.json"));
                let sidecar = out.join(format!("{token}.inputs"));
                if json_path.is_file() && std::fs::read_to_string(&sidecar).is_ok_and(|h| h.trim() == hash) {
                    return Ok(false);
                }
                let cache = build_metric_cache(&scene, &map.map)?;
                let json = serde_json::to_vec(&cache)
                    .map_err(|e| NavsimError::Cache { path: json_path.clone(), message: e.to_string() })?;
                atomic_write(&json_path, &json)?;
                atomic_write(&sidecar, format!("{hash}\n").as_bytes())?;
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
    Ok(CacheSummary { built: built.into_inner(), skipped: skipped.into_inner(), failures })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_hash_depends_on_every_input() {
        let base = input_hash(b"scene", &[1; 32]);
        assert_eq!(base.len(), 64);
        assert_eq!(base, input_hash(b"scene", &[1; 32]));
        assert_ne!(base, input_hash(b"scenf", &[1; 32]));
        assert_ne!(base, input_hash(b"scene", &[2; 32]));
        // Both version stamps are hashed, each as its own length-prefixed part (the layout `.inputs` files of
        // earlier runs are compared against).
        let layout =
            sha256_hex(&[CACHE_BUILDER_VERSION.as_bytes(), METRIC_CACHE_VERSION.as_bytes(), b"scene", &[1; 32]]);
        assert_eq!(base, layout);
    }

    #[test]
    fn sha256_hex_of_one_empty_part() {
        // SHA-256 of 8 zero bytes (the length prefix of one empty part), as `sha256sum` gives it.
        assert_eq!(sha256_hex(&[b""]), "af5570f5a1810b7af78caf4bc70a660f0df51e42baf91d4de5b2328de0e83dfc");
    }
}
