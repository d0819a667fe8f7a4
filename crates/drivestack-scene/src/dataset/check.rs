//! `dataset check`: every problem of a dataset directory, with file and field, without stopping at the first.

use super::envelope::{parse_manifest, parse_map, parse_scene};
use super::error::DatasetError;
use super::fsutil::{checksum_hex, walk_files, TMP_SUFFIX};
use super::manifest::{map_rel_path, scene_rel_path, Manifest, MANIFEST_FILE};
use super::validate::{is_safe_rel_path, map_problems, scene_problems};
use super::writer::{image_kind, ImageKind, PNG_SIGNATURE};
use crate::map::MapId;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

/// One problem: the file (relative to the dataset root), the field inside it when there is one, what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub struct Problem {
    pub file: String,
    pub field: Option<String>,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) if !field.is_empty() => write!(f, "{}: field `{field}`: {}", self.file, self.message),
            _ => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

/// What [`check`] found. `Display` prints one line per problem and a summary line.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CheckReport {
    /// Sorted by file (then field, then message).
    pub problems: Vec<Problem>,
    /// Files read (manifest, maps, scenes, images).
    pub files_checked: usize,
    pub maps_checked: usize,
    pub scenes_checked: usize,
    pub images_checked: usize,
    /// Frames in the scene files read.
    pub frames_checked: usize,
}

impl CheckReport {
    /// Whether no problem was found.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
    /// The problems about one file.
    pub fn problems_of<'a>(&'a self, file: &'a str) -> impl Iterator<Item = &'a Problem> + 'a {
        self.problems.iter().filter(move |p| p.file == file)
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for p in &self.problems {
            writeln!(f, "{p}")?;
        }
        write!(
            f,
            "{}: {} files checked ({} maps, {} scenes, {} frames, {} images), {} problem{}",
            if self.is_ok() { "ok" } else { "FAILED" },
            self.files_checked,
            self.maps_checked,
            self.scenes_checked,
            self.frames_checked,
            self.images_checked,
            self.problems.len(),
            if self.problems.len() == 1 { "" } else { "s" }
        )
    }
}

/// Ids a scene may reference in its map.
#[derive(Default)]
struct MapIds {
    /// Roadblocks and roadblock connectors (what `roadblock_ids` holds).
    blocks: BTreeSet<MapId>,
    lane_connectors: BTreeSet<MapId>,
}

/// Kinds of files by their place in the layout.
enum Place<'a> {
    Map { name: &'a str },
    Scene { log: &'a str, token: &'a str },
    Image,
    Other,
}

fn place(rel: &str) -> Place<'_> {
    let parts: Vec<&str> = rel.split('/').collect();
    match parts.as_slice() {
        ["maps", f] => f.strip_suffix(".json").map_or(Place::Other, |name| Place::Map { name }),
        ["scenes", log, f] => f.strip_suffix(".json").map_or(Place::Other, |token| Place::Scene { log, token }),
        ["sensors", _, _, f] if f.ends_with(".png") || f.ends_with(".jpg") => Place::Image,
        _ => Place::Other,
    }
}

struct Checker<'a> {
    dir: &'a Path,
    report: CheckReport,
    manifest: Option<Manifest>,
}

impl Checker<'_> {
    fn problem(&mut self, file: &str, field: Option<&str>, message: impl Into<String>) {
        self.report.problems.push(Problem {
            file: file.to_string(),
            field: field.map(str::to_string),
            message: message.into(),
        });
    }

    fn error(&mut self, file: &str, e: &DatasetError) {
        let field = e.field().filter(|f| !f.is_empty()).map(str::to_string);
        match e {
            DatasetError::InvalidMany { problems, .. } => {
                for (f, m) in problems {
                    self.problem(file, Some(f), m.clone());
                }
            }
            _ => self.problem(file, field.as_deref(), e.message()),
        }
    }

    /// Reads a file and compares it with its manifest entry.
    fn read(&mut self, rel: &str) -> Option<Vec<u8>> {
        let bytes = match std::fs::read(self.dir.join(rel)) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None, // reported as missing
            Err(e) => {
                self.problem(rel, None, format!("cannot read: {e}"));
                return None;
            }
        };
        self.report.files_checked += 1;
        let entry = self.manifest.as_ref().and_then(|m| m.files.get(rel)).cloned();
        if let Some(entry) = entry {
            if entry.bytes != bytes.len() as u64 {
                let msg = format!("changed after writing: {} bytes, the manifest says {}", bytes.len(), entry.bytes);
                self.problem(rel, None, msg);
            } else if entry.fnv1a64 != checksum_hex(&bytes) {
                self.problem(rel, None, "changed after writing: its checksum differs from the manifest's");
            }
        }
        Some(bytes)
    }
}

/// Checks a dataset directory and reports every problem found. It does not stop at the first: a broken manifest
/// still lets every map, scene and image be checked on its own.
pub fn check(dir: impl AsRef<Path>) -> CheckReport {
    let dir = dir.as_ref();
    let mut c = Checker { dir, report: CheckReport::default(), manifest: None };
    if !dir.is_dir() {
        c.problem(&dir.display().to_string(), None, "not a directory");
        return c.report;
    }

    // Files on disk.
    let mut io_errors = Vec::new();
    let mut on_disk = Vec::new();
    for sub in ["maps", "scenes", "sensors"] {
        on_disk.extend(walk_files(dir, &dir.join(sub), &mut |p, e| io_errors.push((p.display().to_string(), e))));
    }
    for (p, e) in io_errors {
        c.problem(&p, None, format!("cannot list: {e}"));
    }
    let is_tmp = |rel: &str| rel.rsplit('/').next().is_some_and(|n| n.starts_with('.') && n.ends_with(TMP_SUFFIX));
    for rel in on_disk.iter().filter(|r| is_tmp(r)) {
        c.problem(rel, None, "leftover temporary file of an interrupted write");
    }
    on_disk.retain(|r| !is_tmp(r));
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(TMP_SUFFIX) {
                c.problem(&name, None, "leftover temporary file of an interrupted write");
            }
        }
    }

    // The manifest.
    let manifest_path = dir.join(MANIFEST_FILE);
    match std::fs::read(&manifest_path) {
        Ok(bytes) => {
            c.report.files_checked += 1;
            match parse_manifest(&manifest_path, &bytes) {
                Ok(m) => c.manifest = Some(m),
                Err(e) => c.error(MANIFEST_FILE, &e),
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            c.problem(MANIFEST_FILE, None, "missing: the dataset is incomplete (its writer did not finish)")
        }
        Err(e) => c.problem(MANIFEST_FILE, None, format!("cannot read: {e}")),
    }
    if let Some(m) = c.manifest.clone() {
        check_manifest(&mut c, &m, &on_disk);
    }

    // Maps.
    let mut maps: BTreeMap<String, MapIds> = BTreeMap::new();
    let mut missing_maps: BTreeSet<String> = BTreeSet::new();
    let mut map_files: BTreeSet<String> =
        on_disk.iter().filter(|r| matches!(place(r), Place::Map { .. })).cloned().collect();
    if let Some(m) = &c.manifest {
        map_files.extend(m.maps.iter().map(|n| map_rel_path(n)));
    }
    for rel in &map_files {
        let Place::Map { name } = place(rel) else { continue };
        let Some(bytes) = c.read(rel) else {
            missing_maps.insert(name.to_string());
            continue;
        };
        c.report.maps_checked += 1;
        match parse_map(&dir.join(rel), &bytes) {
            Ok(map) => {
                if map.name != name {
                    c.problem(rel, Some("map.name"), format!("{:?} differs from the file name {name:?}", map.name));
                }
                for (f, msg) in map_problems(&map) {
                    c.problem(rel, Some(&f), msg);
                }
                let mut ids = MapIds::default();
                ids.blocks.extend(map.roadblocks.iter().map(|r| r.id));
                ids.blocks.extend(map.roadblock_connectors.iter().map(|r| r.id));
                ids.lane_connectors.extend(map.lane_connectors.iter().map(|r| r.id));
                maps.insert(name.to_string(), ids);
            }
            Err(e) => c.error(rel, &e),
        }
    }

    // Scenes.
    let mut scene_files: BTreeSet<String> =
        on_disk.iter().filter(|r| matches!(place(r), Place::Scene { .. })).cloned().collect();
    if let Some(m) = &c.manifest {
        for (log, entry) in &m.logs {
            scene_files.extend(entry.scenes.iter().map(|t| scene_rel_path(log, t)));
        }
    }
    let mut frames_seen: BTreeMap<String, (String, i64, String)> = BTreeMap::new();
    let mut scene_tokens: BTreeMap<String, String> = BTreeMap::new();
    let mut images: BTreeMap<String, (String, String)> = BTreeMap::new();
    let mut frames_total = 0usize;
    let mut all_scenes_parsed = true;
    for rel in &scene_files {
        let Place::Scene { log, token } = place(rel) else { continue };
        let Some(bytes) = c.read(rel) else {
            all_scenes_parsed = false;
            continue;
        };
        c.report.scenes_checked += 1;
        let scene = match parse_scene(&dir.join(rel), &bytes) {
            Ok(s) => s,
            Err(e) => {
                c.error(rel, &e);
                all_scenes_parsed = false;
                continue;
            }
        };
        c.report.frames_checked += scene.frames.len();
        frames_total += scene.frames.len();
        if scene.token != token {
            c.problem(rel, Some("scene.token"), format!("{:?} differs from the file name {token:?}", scene.token));
        }
        if scene.log_name != log {
            let msg = format!("{:?} differs from the directory name {log:?}", scene.log_name);
            c.problem(rel, Some("scene.log_name"), msg);
        }
        if let Some(prev) = scene_tokens.insert(scene.token.clone(), rel.clone()) {
            c.problem(rel, Some("scene.token"), format!("token {:?} also used by {prev}", scene.token));
        }
        for (f, msg) in scene_problems(&scene) {
            c.problem(rel, Some(&f), msg);
        }
        if let Some(map) = c.manifest.as_ref().and_then(|m| m.logs.get(log)).map(|e| e.map.clone()) {
            if map != scene.map_name {
                let msg = format!("{:?}, but the manifest gives log {log:?} the map {map:?}", scene.map_name);
                c.problem(rel, Some("scene.map_name"), msg);
            }
        }
        match maps.get(&scene.map_name) {
            Some(ids) => {
                for (i, f) in scene.frames.iter().enumerate() {
                    for (k, id) in f.roadblock_ids.iter().enumerate() {
                        if !ids.blocks.contains(id) {
                            let msg =
                                format!("{id} is not a roadblock or roadblock connector of map {:?}", scene.map_name);
                            c.problem(rel, Some(&format!("scene.frames[{i}].roadblock_ids[{k}]")), msg);
                        }
                    }
                    for (k, l) in f.traffic_lights.iter().enumerate() {
                        if !ids.lane_connectors.contains(&l.lane_connector_id) {
                            let msg =
                                format!("{} is not a lane connector of map {:?}", l.lane_connector_id, scene.map_name);
                            c.problem(
                                rel,
                                Some(&format!("scene.frames[{i}].traffic_lights[{k}].lane_connector_id")),
                                msg,
                            );
                        }
                    }
                }
            }
            None if missing_maps.contains(&scene.map_name) || !map_files.contains(&map_rel_path(&scene.map_name)) => {
                let msg = format!("map {:?} does not exist (no {})", scene.map_name, map_rel_path(&scene.map_name));
                c.problem(rel, Some("scene.map_name"), msg);
            }
            None => {} // the map exists but is broken: reported with the map
        }
        for (i, f) in scene.frames.iter().enumerate() {
            if let Some((plog, pts, pfile)) = frames_seen.get(&f.token) {
                if *plog != scene.log_name || *pts != f.timestamp_us {
                    let msg = format!(
                        "frame token {:?} names a frame of log {:?} at {} µs here and of log {plog:?} at {pts} µs in {pfile}",
                        f.token, scene.log_name, f.timestamp_us
                    );
                    c.problem(rel, Some(&format!("scene.frames[{i}].token")), msg);
                }
            } else {
                frames_seen.insert(f.token.clone(), (scene.log_name.clone(), f.timestamp_us, rel.clone()));
            }
            for (cam, img) in &f.images {
                images.entry(img.clone()).or_insert_with(|| (rel.clone(), format!("scene.frames[{i}].images.{cam}")));
            }
            for (cam, img) in &f.teacher_images {
                images
                    .entry(img.clone())
                    .or_insert_with(|| (rel.clone(), format!("scene.frames[{i}].teacher_images.{cam}")));
            }
        }
    }
    if let (Some(m), true) = (c.manifest.clone(), all_scenes_parsed) {
        if m.counts.frames != frames_total {
            c.problem(
                MANIFEST_FILE,
                Some("counts.frames"),
                format!("{}, the scene files hold {frames_total}", m.counts.frames),
            );
        }
        if m.counts.unique_frames != frames_seen.len() {
            let msg =
                format!("{}, the scene files hold {} distinct frame tokens", m.counts.unique_frames, frames_seen.len());
            c.problem(MANIFEST_FILE, Some("counts.unique_frames"), msg);
        }
    }

    // Images: referenced ones and every image file on disk.
    let disk_set: BTreeSet<&str> = on_disk.iter().map(String::as_str).collect();
    let mut image_files: BTreeSet<String> = images.keys().cloned().collect();
    image_files.extend(on_disk.iter().filter(|r| matches!(place(r), Place::Image)).cloned());
    for rel in &image_files {
        let referenced = images.get(rel).cloned();
        if !is_safe_rel_path(rel) {
            continue; // reported with the scene
        }
        let Some(bytes) = c.read(rel) else {
            if let Some((scene, field)) = &referenced {
                c.problem(scene, Some(field), format!("image {rel} does not exist"));
            }
            continue;
        };
        c.report.images_checked += 1;
        if referenced.is_none() && all_scenes_parsed && disk_set.contains(rel.as_str()) {
            c.problem(rel, None, "image not referenced by any scene");
        }
        let expected = if rel.ends_with(".png") {
            Some(ImageKind::Png)
        } else if rel.ends_with(".jpg") || rel.ends_with(".jpeg") {
            Some(ImageKind::Jpeg)
        } else {
            None
        };
        if let Some(msg) = image_problem(&bytes, expected) {
            c.problem(rel, None, msg);
        }
    }

    c.report.problems.sort();
    c.report
}

/// What is wrong with an image's bytes, judged by its signature and trailer (no decoding).
pub(crate) fn image_problem(bytes: &[u8], expected: Option<ImageKind>) -> Option<String> {
    if bytes.is_empty() {
        return Some("empty image file".into());
    }
    let kind = image_kind(bytes);
    match (kind, expected) {
        (None, _) => Some("neither a PNG nor a JPEG (bad signature)".into()),
        (Some(k), Some(e)) if k != e => Some(format!("the extension says {e:?}, the signature says {k:?}")),
        (Some(ImageKind::Png), _) => {
            const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
            (bytes.len() < PNG_SIGNATURE.len() + IEND.len() || !bytes.ends_with(&IEND))
                .then(|| "PNG without its IEND trailer: the file looks truncated".to_string())
        }
        (Some(ImageKind::Jpeg), _) => (!bytes.ends_with(&[0xff, 0xd9]))
            .then(|| "JPEG without its end-of-image marker: the file looks truncated".to_string()),
    }
}

/// The manifest against itself and the files on disk.
fn check_manifest(c: &mut Checker<'_>, m: &Manifest, on_disk: &[String]) {
    const F: &str = MANIFEST_FILE;
    let scenes: usize = m.logs.values().map(|l| l.scenes.len()).sum();
    if m.counts.logs != m.logs.len() {
        c.problem(F, Some("counts.logs"), format!("{}, but logs lists {}", m.counts.logs, m.logs.len()));
    }
    if m.counts.scenes != scenes {
        c.problem(F, Some("counts.scenes"), format!("{}, but logs list {scenes} scenes", m.counts.scenes));
    }
    let mut per_split: BTreeMap<&str, usize> = m.splits.keys().map(|s| (s.as_str(), 0)).collect();
    for (name, log) in &m.logs {
        *per_split.entry(log.split.as_str()).or_default() += log.scenes.len();
        if !m.splits.get(&log.split).is_some_and(|v| v.contains(name)) {
            let msg = format!("log {name:?} is in split {:?}, which does not list it", log.split);
            c.problem(F, Some(&format!("logs.{name}.split")), msg);
        }
        if !m.maps.contains(&log.map) {
            c.problem(F, Some(&format!("logs.{name}.map")), format!("map {:?} is not in maps", log.map));
        }
        for t in &log.scenes {
            let rel = scene_rel_path(name, t);
            if !m.files.contains_key(&rel) {
                c.problem(F, Some(&format!("logs.{name}.scenes")), format!("scene {t:?} has no entry in files"));
            }
        }
    }
    for (split, logs) in &m.splits {
        for l in logs {
            if m.logs.get(l).is_none_or(|e| e.split != *split) {
                c.problem(F, Some(&format!("splits.{split}")), format!("log {l:?} is not a log of this split"));
            }
        }
    }
    for (split, n) in per_split {
        let listed = m.counts.scenes_per_split.get(split).copied().unwrap_or(0);
        if listed != n {
            c.problem(F, Some(&format!("counts.scenes_per_split.{split}")), format!("{listed}, but logs list {n}"));
        }
    }
    for name in &m.maps {
        if !m.files.contains_key(&map_rel_path(name)) {
            c.problem(F, Some("maps"), format!("map {name:?} has no entry in files"));
        }
    }
    let images = m.files.keys().filter(|k| k.starts_with("sensors/")).count();
    if m.counts.images != images {
        c.problem(F, Some("counts.images"), format!("{}, but files lists {images} images", m.counts.images));
    }
    let disk: BTreeSet<&str> = on_disk.iter().map(String::as_str).collect();
    for rel in m.files.keys() {
        if !is_safe_rel_path(rel) || matches!(place(rel), Place::Other) {
            c.problem(F, Some("files"), format!("{rel:?} is not a path of the dataset layout"));
        } else if !disk.contains(rel.as_str()) {
            c.problem(rel, None, "missing (listed in the manifest)");
        }
    }
    for rel in on_disk {
        if m.files.contains_key(rel) {
            continue;
        }
        c.problem(rel, None, "extra file: not listed in the manifest");
    }
}
