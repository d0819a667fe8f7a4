//! The dataset reader: opens the manifest, loads maps and scenes on demand, streams scenes one file at a time.

use super::envelope::{parse_manifest, parse_map, parse_scene};
use super::error::DatasetError;
use super::fsutil::read;
use super::manifest::{map_rel_path, scene_rel_path, Manifest, MANIFEST_FILE};
use super::validate::is_safe_rel_path;
use super::Result;
use crate::map::MapLayers;
use crate::scene::Scene;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// An open dataset. It holds the manifest and a token index only; maps and scenes are read when asked for.
/// `Dataset` is `Sync`: threads may load scenes from one instance.
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    /// Scene token → log name.
    log_of: BTreeMap<String, String>,
}

impl Dataset {
    /// Opens the dataset in `dir`: reads `manifest.json` and checks its format and version. A directory without
    /// a manifest (an unfinished write) is refused with [`DatasetError::MissingManifest`].
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let path = dir.join(MANIFEST_FILE);
        if !path.exists() {
            return Err(DatasetError::MissingManifest { path: dir });
        }
        let manifest = parse_manifest(&path, &read(&path)?)?;
        let mut log_of = BTreeMap::new();
        for (name, log) in &manifest.logs {
            for t in &log.scenes {
                if let Some(prev) = log_of.insert(t.clone(), name.clone()) {
                    let msg = format!("scene token {t:?} is listed in logs {prev:?} and {name:?}");
                    return Err(DatasetError::invalid(path, format!("logs.{name}.scenes"), msg));
                }
            }
        }
        Ok(Dataset { dir, manifest, log_of })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Split names, sorted.
    pub fn splits(&self) -> impl Iterator<Item = &str> {
        self.manifest.splits.keys().map(String::as_str)
    }

    /// Number of scenes of a split (all with `None`; 0 for an unknown split).
    pub fn len(&self, split: Option<&str>) -> usize {
        match split {
            None => self.manifest.counts.scenes,
            Some(s) => self.manifest.logs.values().filter(|l| l.split == s).map(|l| l.scenes.len()).sum(),
        }
    }

    /// Whether the dataset holds no scene.
    pub fn is_empty(&self) -> bool {
        self.log_of.is_empty()
    }

    fn check_split(&self, split: Option<&str>) -> Result<()> {
        match split {
            Some(s) if !self.manifest.splits.contains_key(s) => Err(DatasetError::UnknownSplit {
                path: self.dir.join(MANIFEST_FILE),
                split: s.to_string(),
                known: self.manifest.splits.keys().cloned().collect(),
            }),
            _ => Ok(()),
        }
    }

    /// Scene tokens of a split (all with `None`): by log name, then in each log's time order.
    pub fn scene_tokens(&self, split: Option<&str>) -> Result<Vec<&str>> {
        self.check_split(split)?;
        Ok(self.manifest.scene_tokens(split))
    }

    /// The log that holds a scene.
    pub fn log_of(&self, token: &str) -> Option<&str> {
        self.log_of.get(token).map(String::as_str)
    }

    /// Path of a scene's file.
    pub fn scene_path(&self, token: &str) -> Option<PathBuf> {
        self.log_of(token).map(|log| self.dir.join(scene_rel_path(log, token)))
    }

    /// Loads a map by name.
    pub fn load_map(&self, name: &str) -> Result<MapLayers> {
        if !self.manifest.maps.iter().any(|m| m == name) {
            return Err(DatasetError::UnknownMap { path: self.dir.join(MANIFEST_FILE), name: name.to_string() });
        }
        let path = self.dir.join(map_rel_path(name));
        let map = parse_map(&path, &read(&path)?)?;
        if map.name != name {
            let msg = format!("map name {:?} differs from the file name {name:?}", map.name);
            return Err(DatasetError::invalid(path, "map.name", msg));
        }
        Ok(map)
    }

    /// Loads a scene by token.
    pub fn scene(&self, token: &str) -> Result<Scene> {
        self.scene_and_bytes(token).map(|(scene, _)| scene)
    }

    /// Loads a scene by token together with its file's bytes (read once), for callers that hash the file.
    pub fn scene_and_bytes(&self, token: &str) -> Result<(Scene, Vec<u8>)> {
        let path = self.scene_path(token).ok_or_else(|| DatasetError::UnknownScene {
            path: self.dir.join(MANIFEST_FILE),
            token: token.to_string(),
        })?;
        let bytes = read(&path)?;
        let scene = parse_scene(&path, &bytes)?;
        if scene.token != token {
            let msg = format!("token {:?} differs from the file name {token:?}", scene.token);
            return Err(DatasetError::invalid(path, "scene.token", msg));
        }
        Ok((scene, bytes))
    }

    /// Streams the scenes of a split (all with `None`), one file at a time, in [`Dataset::scene_tokens`] order.
    /// An unknown split yields a single error.
    pub fn scenes(&self, split: Option<&str>) -> impl Iterator<Item = Result<Scene>> + '_ {
        let (tokens, err) = match self.scene_tokens(split) {
            Ok(t) => (t, None),
            Err(e) => (Vec::new(), Some(e)),
        };
        err.map(Err).into_iter().chain(tokens.into_iter().map(move |t| self.scene(t)))
    }

    /// The absolute path of a file named relative to the dataset root (e.g. a `Frame::images` entry); `None`
    /// for a path that would leave the dataset (absolute, `..`, unsafe names).
    pub fn resolve(&self, rel: &str) -> Option<PathBuf> {
        is_safe_rel_path(rel).then(|| self.dir.join(rel))
    }
}
