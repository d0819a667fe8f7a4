//! The top-level wrapper of every JSON file (`format`, `format_version`, payload) and path-aware parsing.

use super::error::DatasetError;
use super::manifest::Manifest;
use super::{Result, DATASET_FORMAT, FORMAT_VERSION, MAP_FORMAT, SCENE_FORMAT};
use crate::map::MapLayers;
use crate::scene::Scene;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A scene file as written.
#[derive(Serialize)]
struct SceneFileOut<'a> {
    format: &'static str,
    format_version: u32,
    scene: &'a Scene,
}

/// A scene file as read.
#[derive(Deserialize)]
struct SceneFileIn {
    format: String,
    format_version: u64,
    scene: Scene,
}

#[derive(Serialize)]
struct MapFileOut<'a> {
    format: &'static str,
    format_version: u32,
    map: &'a MapLayers,
}

#[derive(Deserialize)]
struct MapFileIn {
    format: String,
    format_version: u64,
    map: MapLayers,
}

/// Only the header, to explain a file that does not parse as the expected kind.
#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    format_version: Option<serde_json::Value>,
}

fn serialize_err(path: &Path, e: serde_json::Error) -> DatasetError {
    DatasetError::Serialize { path: path.to_path_buf(), message: e.to_string() }
}

/// Compact JSON of a scene file, with a trailing newline.
pub(crate) fn scene_bytes(path: &Path, scene: &Scene) -> Result<Vec<u8>> {
    let mut v = serde_json::to_vec(&SceneFileOut { format: SCENE_FORMAT, format_version: FORMAT_VERSION, scene })
        .map_err(|e| serialize_err(path, e))?;
    v.push(b'\n');
    Ok(v)
}

/// Compact JSON of a map file, with a trailing newline.
pub(crate) fn map_bytes(path: &Path, map: &MapLayers) -> Result<Vec<u8>> {
    let mut v = serde_json::to_vec(&MapFileOut { format: MAP_FORMAT, format_version: FORMAT_VERSION, map })
        .map_err(|e| serialize_err(path, e))?;
    v.push(b'\n');
    Ok(v)
}

/// Pretty JSON of the manifest, with a trailing newline.
pub(crate) fn manifest_bytes(path: &Path, manifest: &Manifest) -> Result<Vec<u8>> {
    let mut v = serde_json::to_vec_pretty(manifest).map_err(|e| serialize_err(path, e))?;
    v.push(b'\n');
    Ok(v)
}

/// Parses a scene file.
pub(crate) fn parse_scene(path: &Path, bytes: &[u8]) -> Result<Scene> {
    let f: SceneFileIn = parse_typed(path, bytes, SCENE_FORMAT)?;
    check_header(path, &f.format, f.format_version, SCENE_FORMAT)?;
    Ok(f.scene)
}

/// Parses a map file.
pub(crate) fn parse_map(path: &Path, bytes: &[u8]) -> Result<MapLayers> {
    let f: MapFileIn = parse_typed(path, bytes, MAP_FORMAT)?;
    check_header(path, &f.format, f.format_version, MAP_FORMAT)?;
    Ok(f.map)
}

/// Parses a manifest.
pub(crate) fn parse_manifest(path: &Path, bytes: &[u8]) -> Result<Manifest> {
    let m: Manifest = parse_typed(path, bytes, DATASET_FORMAT)?;
    check_header(path, &m.format, m.format_version, DATASET_FORMAT)?;
    Ok(m)
}

fn check_header(path: &Path, format: &str, version: u64, expected: &'static str) -> Result<()> {
    if format != expected {
        return Err(DatasetError::WrongFormat { path: path.to_path_buf(), expected, found: format.to_string() });
    }
    if version != FORMAT_VERSION as u64 {
        return Err(DatasetError::WrongVersion { path: path.to_path_buf(), found: version, supported: FORMAT_VERSION });
    }
    Ok(())
}

/// Parses `bytes` as `T`, tracking the field path. When that fails, a wrong `format` or `format_version` in the
/// header is the better explanation (a file of another kind or version rarely has our shape), so it is reported
/// instead of the field error.
fn parse_typed<T: DeserializeOwned>(path: &Path, bytes: &[u8], expected: &'static str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let result = serde_path_to_error::deserialize::<_, T>(&mut de);
    let err = match result {
        Ok(v) => match de.end() {
            Ok(()) => return Ok(v),
            Err(e) => return Err(parse_error(path, None, e)),
        },
        Err(e) => e,
    };
    if let Ok(h) = serde_json::from_slice::<Header>(bytes) {
        if let Some(found) = h.format.filter(|f| f != expected) {
            return Err(DatasetError::WrongFormat { path: path.to_path_buf(), expected, found });
        }
        if let Some(found) = h.format_version.as_ref().and_then(serde_json::Value::as_u64) {
            if found != FORMAT_VERSION as u64 {
                return Err(DatasetError::WrongVersion { path: path.to_path_buf(), found, supported: FORMAT_VERSION });
            }
        }
    }
    let field = err.path().to_string();
    let field = (field != ".").then_some(field);
    Err(parse_error(path, field, err.into_inner()))
}

/// A parse error with the field path completed for missing fields (`scene.frames[0]` + `token`).
fn parse_error(path: &Path, field: Option<String>, e: serde_json::Error) -> DatasetError {
    let (line, column) = (e.line(), e.column());
    let full = e.to_string();
    let suffix = format!(" at line {line} column {column}");
    let message = full.strip_suffix(&suffix).unwrap_or(&full).to_string();
    let field = match message.strip_prefix("missing field `").and_then(|r| r.strip_suffix('`')) {
        Some(name) => Some(match field {
            Some(f) => format!("{f}.{name}"),
            None => name.to_string(),
        }),
        None => field,
    };
    let truncated = e.classify() == serde_json::error::Category::Eof;
    DatasetError::Parse { path: path.to_path_buf(), field, message, line, column, truncated }
}
