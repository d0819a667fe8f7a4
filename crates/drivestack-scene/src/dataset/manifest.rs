//! `manifest.json`: what a dataset holds, how it was made, and every file it owns.

use crate::camera::CameraName;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The manifest's file name in the dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The index of a dataset. Every map is a `BTreeMap` and every list is sorted, so that the file does not depend
/// on the order in which scenes were written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`super::DATASET_FORMAT`].
    pub format: String,
    /// [`super::FORMAT_VERSION`] when written by this build.
    pub format_version: u64,
    /// The generator's resolved configuration (free JSON; `null` when unknown).
    pub generator: serde_json::Value,
    /// The seed of the generator, when there is one.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Split name → its log names, sorted.
    pub splits: BTreeMap<String, Vec<String>>,
    /// Log name → its map, split and scenes.
    pub logs: BTreeMap<String, LogEntry>,
    /// Names of the maps stored under `maps/`, sorted.
    pub maps: Vec<String>,
    pub counts: Counts,
    /// Every file of the dataset but the manifest (maps, scenes, images), by path relative to the dataset root.
    pub files: BTreeMap<String, FileEntry>,
}

/// One log of the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LogEntry {
    /// Name of its map (a file `maps/<map>.json`).
    pub map: String,
    pub split: String,
    /// Its scene tokens in time order (by the current frame's timestamp, then token).
    pub scenes: Vec<String>,
}

/// Totals of a dataset.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counts {
    pub logs: usize,
    pub scenes: usize,
    /// Scenes of each split (every split of the manifest appears).
    pub scenes_per_split: BTreeMap<String, usize>,
    /// Frames summed over scene files (a frame shared by overlapping scenes counts once per scene).
    pub frames: usize,
    /// Distinct frame tokens.
    pub unique_frames: usize,
    /// Sensor image files.
    pub images: usize,
}

/// Size and checksum of one file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    pub bytes: u64,
    /// [`super::fnv1a64`] of the content, 16 hex digits.
    pub fnv1a64: String,
}

impl Manifest {
    /// Scene tokens of a split (all splits with `None`), by log name and then in each log's time order.
    pub fn scene_tokens(&self, split: Option<&str>) -> Vec<&str> {
        self.logs
            .values()
            .filter(|l| split.is_none_or(|s| l.split == s))
            .flat_map(|l| l.scenes.iter().map(String::as_str))
            .collect()
    }
    /// The log holding a scene token (a linear search; [`super::Dataset`] keeps an index).
    pub fn log_of(&self, token: &str) -> Option<&str> {
        self.logs.iter().find(|(_, l)| l.scenes.iter().any(|t| t == token)).map(|(n, _)| n.as_str())
    }
}

/// `maps/<name>.json`.
pub fn map_rel_path(name: &str) -> String {
    format!("maps/{name}.json")
}

/// `scenes/<log>/<token>.json`.
pub fn scene_rel_path(log_name: &str, token: &str) -> String {
    format!("scenes/{log_name}/{token}.json")
}

/// `sensors/<log>/<CAM_X>/<frame token>.<ext>` (`ext` is `png` or `jpg`).
pub fn image_rel_path(log_name: &str, camera: CameraName, frame_token: &str, ext: &str) -> String {
    format!("sensors/{log_name}/{}/{frame_token}.{ext}", camera.as_str())
}

/// Suffix of the camera directory of teacher renders: `CAM_F0` → `CAM_F0_teacher`.
pub const TEACHER_DIR_SUFFIX: &str = "_teacher";

/// `sensors/<log>/<CAM_X>_teacher/<frame token>.<ext>`: a teacher render (RAP-style rasterized twin) of a camera,
/// referenced by `Frame::teacher_images`.
pub fn teacher_image_rel_path(log_name: &str, camera: CameraName, frame_token: &str, ext: &str) -> String {
    format!("sensors/{log_name}/{}{TEACHER_DIR_SUFFIX}/{frame_token}.{ext}", camera.as_str())
}
