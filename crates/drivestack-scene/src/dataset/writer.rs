//! The dataset writer: atomic files, usable from many threads, the manifest last.

use super::check::image_problem;
use super::envelope::{manifest_bytes, map_bytes, parse_manifest, scene_bytes};
use super::error::DatasetError;
use super::fsutil::{atomic_write, checksum_hex, create_dir_all, read, sync_dir, TMP_SUFFIX};
use super::manifest::{
    image_rel_path, map_rel_path, scene_rel_path, teacher_image_rel_path, Counts, FileEntry, LogEntry, Manifest,
    MANIFEST_FILE,
};
use super::validate::{is_safe_name, map_problems, scene_problems};
use super::{Result, DATASET_FORMAT, FORMAT_VERSION};
use crate::camera::CameraName;
use crate::map::MapLayers;
use crate::scene::Scene;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Writes a dataset directory. Methods take `&self` (bookkeeping sits behind a mutex, files are written outside
/// it), so scenes of different logs can be written from rayon threads; the manifest is sorted and does not depend
/// on the write order. Nothing is complete until [`DatasetWriter::finish`] writes `manifest.json`: a writer
/// dropped before that leaves a directory that [`super::Dataset::open`] refuses.
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    generator: serde_json::Value,
    seed: Option<u64>,
    book: Mutex<Book>,
    /// Set by [`DatasetWriter::update`]: `sensors/` was kept and its images may be reused.
    kept: Option<Kept>,
}

/// What an update knows about the images it kept.
#[derive(Debug)]
struct Kept {
    /// The previous manifest's image entries, when that manifest parsed and had the same generator and seed;
    /// empty otherwise.
    previous: BTreeMap<String, FileEntry>,
    /// Whether a previous manifest existed. Without one (an interrupted generation) an image is judged by its
    /// signature and trailer alone.
    had_manifest: bool,
}

/// Which image set of a frame: the sensor image (`Frame::images`) or the teacher render (`Frame::teacher_images`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageRole {
    Sensor,
    Teacher,
}

impl ImageRole {
    /// The image's path relative to the dataset root.
    pub fn rel_path(self, log_name: &str, camera: CameraName, frame_token: &str, ext: &str) -> String {
        match self {
            ImageRole::Sensor => image_rel_path(log_name, camera, frame_token, ext),
            ImageRole::Teacher => teacher_image_rel_path(log_name, camera, frame_token, ext),
        }
    }
}

#[derive(Debug, Default)]
struct Book {
    maps: BTreeSet<String>,
    logs: BTreeMap<String, LogBook>,
    /// Scene token → log, to refuse a token written twice.
    scene_tokens: BTreeMap<String, String>,
    /// Frame token → (log, timestamp): one token is one frame.
    frame_tokens: BTreeMap<String, (String, i64)>,
    frames: usize,
    /// Files written or being written (the flag says the write completed).
    files: BTreeMap<String, (FileEntry, bool)>,
    dirs: BTreeSet<PathBuf>,
}

#[derive(Debug)]
struct LogBook {
    map: String,
    split: String,
    /// (current timestamp, token).
    scenes: Vec<(i64, String)>,
}

/// The names the writer owns inside a dataset directory; `overwrite` removes only these.
const OWNED: [&str; 4] = [MANIFEST_FILE, "maps", "scenes", "sensors"];

impl DatasetWriter {
    /// Starts a dataset in `dir` (created when missing). A non-empty `dir` is refused unless `overwrite`, which
    /// deletes the manifest first (so the directory is never a complete dataset with stale parts), then
    /// `maps/`, `scenes/`, `sensors/` and leftover temporary files; other files are left alone.
    /// `generator` is the generator's resolved config, stored verbatim in the manifest.
    pub fn create(
        dir: impl AsRef<Path>,
        generator: serde_json::Value,
        seed: Option<u64>,
        overwrite: bool,
    ) -> Result<DatasetWriter> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() {
            let mut entries = fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            if entries.next().is_some() {
                if !overwrite {
                    return Err(DatasetError::NotEmpty { path: dir });
                }
                Self::clear(&dir)?;
            }
        }
        Self::start(dir, generator, seed)
    }

    /// Creates `maps/` and `scenes/` and the writer.
    fn start(dir: PathBuf, generator: serde_json::Value, seed: Option<u64>) -> Result<DatasetWriter> {
        create_dir_all(&dir.join("maps"))?;
        create_dir_all(&dir.join("scenes"))?;
        let dirs = [dir.clone(), dir.join("maps"), dir.join("scenes")].into_iter().collect();
        Ok(DatasetWriter { dir, generator, seed, book: Mutex::new(Book { dirs, ..Book::default() }), kept: None })
    }

    /// Rewrites the dataset in `dir` in place, keeping its images: like [`DatasetWriter::create`] with
    /// `overwrite`, except that `sensors/` stays. Images can then be taken over with
    /// [`DatasetWriter::reuse_image`]; [`DatasetWriter::finish`] deletes every file under `sensors/` that was
    /// neither reused nor written. An absent or empty `dir` is simply created. A non-empty `dir` that holds none
    /// of a dataset's names (`manifest.json`, `maps/`, `scenes/`, `sensors/`) is refused, so that an update never
    /// takes over an unrelated directory.
    ///
    /// Reuse is judged against the previous manifest, read before it is deleted: an image is reused when its size
    /// and checksum match the entry there, and that manifest's `generator` and `seed` equal the new ones (a
    /// different configuration may draw different pictures under the same names). Without a previous manifest
    /// (an interrupted run) an image is reused when it passes the signature and trailer check of [`super::check`].
    pub fn update(dir: impl AsRef<Path>, generator: serde_json::Value, seed: Option<u64>) -> Result<DatasetWriter> {
        let dir = dir.as_ref().to_path_buf();
        let non_empty = dir.exists() && {
            let mut entries = fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            entries.next().is_some()
        };
        if !non_empty {
            return Self::create(dir, generator, seed, false);
        }
        if !OWNED.iter().any(|n| dir.join(n).exists()) {
            return Err(DatasetError::NotEmpty { path: dir });
        }
        let manifest_path = dir.join(MANIFEST_FILE);
        let had_manifest = manifest_path.exists();
        let previous = if had_manifest {
            // A manifest that does not parse reuses nothing (every image is rendered again).
            match read(&manifest_path).and_then(|b| parse_manifest(&manifest_path, &b)) {
                Ok(m) if m.generator == generator && m.seed == seed => {
                    m.files.into_iter().filter(|(k, _)| k.starts_with("sensors/")).collect()
                }
                _ => BTreeMap::new(),
            }
        } else {
            BTreeMap::new()
        };
        for name in OWNED.iter().filter(|n| **n != "sensors") {
            let p = dir.join(name);
            let r = if p.is_dir() { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
            match r {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(DatasetError::io(p, e)),
            }
            if *name == MANIFEST_FILE {
                sync_dir(&dir)?;
            }
        }
        let mut w = Self::start(dir, generator, seed)?;
        w.kept = Some(Kept { previous, had_manifest });
        Ok(w)
    }

    fn clear(dir: &Path) -> Result<()> {
        for name in OWNED {
            let p = dir.join(name);
            let r = if p.is_dir() { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
            match r {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(DatasetError::io(p, e)),
            }
            if name == MANIFEST_FILE {
                sync_dir(dir)?;
            }
        }
        for entry in fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(TMP_SUFFIX) {
                fs::remove_file(entry.path()).map_err(|e| DatasetError::io(entry.path(), e))?;
            }
        }
        Ok(())
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn book(&self) -> std::sync::MutexGuard<'_, Book> {
        // A panic in another writer thread poisons the lock; the bookkeeping itself stays consistent because every
        // update is a single insert, so carry on.
        self.book.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Reserves `rel`, writes it atomically and records its size and checksum. A second write of the same path
    /// is refused, unless `allow_identical` and the bytes are the same (then nothing is written again).
    fn write_file(&self, rel: String, bytes: &[u8], allow_identical: bool) -> Result<()> {
        let path = self.dir.join(&rel);
        let parent = path.parent().map(Path::to_path_buf).unwrap_or_else(|| self.dir.clone());
        let entry = FileEntry { bytes: bytes.len() as u64, fnv1a64: checksum_hex(bytes) };
        {
            let mut book = self.book();
            if let Some((prev, _)) = book.files.get(&rel) {
                return if allow_identical && *prev == entry {
                    Ok(())
                } else {
                    Err(DatasetError::invalid(&path, "", "written twice with different content"))
                };
            }
            book.files.insert(rel.clone(), (entry, false));
            book.dirs.insert(parent.clone());
        }
        // Always (idempotent): another thread may have registered this directory but not created it yet.
        create_dir_all(&parent)?;
        atomic_write(&path, bytes)?;
        if let Some(e) = self.book().files.get_mut(&rel) {
            e.1 = true;
        }
        Ok(())
    }

    /// Writes a map (`maps/<name>.json`); each map once. Refuses a map that breaks the format's rules.
    pub fn write_map(&self, map: &MapLayers) -> Result<()> {
        let rel = map_rel_path(&map.name);
        let path = self.dir.join(&rel);
        let problems = map_problems(map);
        if !problems.is_empty() {
            return Err(DatasetError::InvalidMany { path, problems });
        }
        if !self.book().maps.insert(map.name.clone()) {
            return Err(DatasetError::invalid(path, "map.name", format!("map {:?} written twice", map.name)));
        }
        let bytes = map_bytes(&path, map)?;
        self.write_file(rel, &bytes, false)
    }

    /// Writes a scene of `split` (`scenes/<log>/<token>.json`). A log belongs to one split and one map; a
    /// scene token is written once; a frame token always names the same frame (log and timestamp). The map may
    /// be written before or after its scenes, but before [`DatasetWriter::finish`].
    pub fn write_scene(&self, split: &str, scene: &Scene) -> Result<()> {
        let rel = scene_rel_path(&scene.log_name, &scene.token);
        let path = self.dir.join(&rel);
        let mut problems = scene_problems(scene);
        if !is_safe_name(split) {
            problems.push(("split".into(), format!("{split:?} is not a safe split name")));
        }
        if !problems.is_empty() {
            return Err(DatasetError::InvalidMany { path, problems });
        }
        {
            let mut book = self.book();
            if let Some(log) = book.scene_tokens.get(&scene.token) {
                let msg = format!("scene token {:?} already written in log {log:?}", scene.token);
                return Err(DatasetError::invalid(path, "scene.token", msg));
            }
            if let Some(log) = book.logs.get(&scene.log_name) {
                if log.split != split {
                    let msg = format!("log {:?} is in split {:?}, not {split:?}", scene.log_name, log.split);
                    return Err(DatasetError::invalid(path, "scene.log_name", msg));
                }
                if log.map != scene.map_name {
                    let msg = format!("log {:?} uses map {:?}, not {:?}", scene.log_name, log.map, scene.map_name);
                    return Err(DatasetError::invalid(path, "scene.map_name", msg));
                }
            }
            for (i, f) in scene.frames.iter().enumerate() {
                if let Some((log, ts)) = book.frame_tokens.get(&f.token) {
                    if *log != scene.log_name || *ts != f.timestamp_us {
                        let msg = format!(
                            "frame token {:?} already names a frame of log {log:?} at {ts} µs, not {:?} at {} µs",
                            f.token, scene.log_name, f.timestamp_us
                        );
                        return Err(DatasetError::invalid(path, format!("scene.frames[{i}].token"), msg));
                    }
                }
            }
            for f in &scene.frames {
                book.frame_tokens.insert(f.token.clone(), (scene.log_name.clone(), f.timestamp_us));
            }
            book.frames += scene.frames.len();
            book.scene_tokens.insert(scene.token.clone(), scene.log_name.clone());
            let log = book.logs.entry(scene.log_name.clone()).or_insert_with(|| LogBook {
                map: scene.map_name.clone(),
                split: split.to_string(),
                scenes: Vec::new(),
            });
            log.scenes.push((scene.current_frame().timestamp_us, scene.token.clone()));
        }
        let bytes = scene_bytes(&path, scene)?;
        self.write_file(rel, &bytes, false)
    }

    /// Writes a sensor image (PNG or JPEG, recognised by its signature) to
    /// `sensors/<log>/<CAM_X>/<frame token>.<png|jpg>` and returns that path relative to the dataset root, the
    /// value to put in `Frame::images`. Scenes that share a frame may write its image again: identical bytes are
    /// accepted (and not rewritten), different bytes are refused.
    pub fn write_image(&self, log_name: &str, camera: CameraName, frame_token: &str, bytes: &[u8]) -> Result<String> {
        self.write_role_image(ImageRole::Sensor, log_name, camera, frame_token, bytes)
    }

    /// [`DatasetWriter::write_image`] for a teacher render: `sensors/<log>/<CAM_X>_teacher/<frame token>.<ext>`,
    /// the value to put in `Frame::teacher_images`.
    pub fn write_teacher_image(
        &self,
        log_name: &str,
        camera: CameraName,
        frame_token: &str,
        bytes: &[u8],
    ) -> Result<String> {
        self.write_role_image(ImageRole::Teacher, log_name, camera, frame_token, bytes)
    }

    /// Writes an image of either role.
    pub fn write_role_image(
        &self,
        role: ImageRole,
        log_name: &str,
        camera: CameraName,
        frame_token: &str,
        bytes: &[u8],
    ) -> Result<String> {
        let ext = match image_kind(bytes) {
            Some(ImageKind::Png) => "png",
            Some(ImageKind::Jpeg) => "jpg",
            None => "bin",
        };
        let rel = role.rel_path(log_name, camera, frame_token, ext);
        let path = self.dir.join(&rel);
        if ext == "bin" {
            return Err(DatasetError::invalid(path, "", "neither a PNG nor a JPEG (by the file signature)"));
        }
        for (field, v) in [("log_name", log_name), ("frame_token", frame_token)] {
            if !is_safe_name(v) {
                return Err(DatasetError::invalid(path, field, format!("{v:?} is not a safe file name")));
            }
        }
        self.book().dirs.insert(self.dir.join("sensors"));
        self.write_file(rel.clone(), bytes, true)?;
        Ok(rel)
    }

    /// Takes over an image kept by [`DatasetWriter::update`] when it is valid (see there), recording it in the
    /// manifest as if it had been written; returns its path relative to the dataset root, or `None` when it must
    /// be written again (missing, corrupt, changed, or this writer is not an update). `ext` is `png` or `jpg`.
    pub fn reuse_image(
        &self,
        role: ImageRole,
        log_name: &str,
        camera: CameraName,
        frame_token: &str,
        ext: &str,
    ) -> Result<Option<String>> {
        let Some(kept) = &self.kept else { return Ok(None) };
        if !is_safe_name(log_name) || !is_safe_name(frame_token) || !matches!(ext, "png" | "jpg") {
            return Ok(None);
        }
        let rel = role.rel_path(log_name, camera, frame_token, ext);
        let path = self.dir.join(&rel);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(DatasetError::io(path, e)),
        };
        let entry = FileEntry { bytes: bytes.len() as u64, fnv1a64: checksum_hex(&bytes) };
        let expected = if ext == "png" { ImageKind::Png } else { ImageKind::Jpeg };
        let valid = if kept.had_manifest {
            kept.previous.get(&rel) == Some(&entry) && image_problem(&bytes, Some(expected)).is_none()
        } else {
            image_problem(&bytes, Some(expected)).is_none()
        };
        if !valid {
            return Ok(None);
        }
        let mut book = self.book();
        if let Some((prev, _)) = book.files.get(&rel) {
            return if *prev == entry {
                Ok(Some(rel))
            } else {
                Err(DatasetError::invalid(&path, "", "written twice with different content"))
            };
        }
        book.files.insert(rel.clone(), (entry, true));
        if let Some(parent) = path.parent() {
            book.dirs.insert(parent.to_path_buf());
        }
        book.dirs.insert(self.dir.join("sensors"));
        Ok(Some(rel))
    }

    /// Deletes the files under `sensors/` that this writer neither wrote nor reused (an update's leftovers).
    fn remove_stale_sensors(dir: &Path, files: &BTreeMap<String, FileEntry>) -> Result<()> {
        let root = dir.join("sensors");
        let mut stack = vec![root];
        while let Some(d) = stack.pop() {
            let entries = match fs::read_dir(&d) {
                Ok(e) => e,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => return Err(DatasetError::io(d, e)),
            };
            for entry in entries {
                let entry = entry.map_err(|e| DatasetError::io(&d, e))?;
                let p = entry.path();
                let is_dir = entry.file_type().map_err(|e| DatasetError::io(&p, e))?.is_dir();
                if is_dir {
                    stack.push(p);
                    continue;
                }
                let rel = p.strip_prefix(dir).map(|r| r.to_string_lossy().replace('\\', "/"));
                if !rel.as_ref().is_ok_and(|r| files.contains_key(r)) {
                    fs::remove_file(&p).map_err(|e| DatasetError::io(&p, e))?;
                }
            }
        }
        Ok(())
    }

    /// Checks that every log's map was written, syncs the directories and writes `manifest.json` (atomically,
    /// last). Returns the manifest.
    pub fn finish(self) -> Result<Manifest> {
        let book = self.book.into_inner().unwrap_or_else(|p| p.into_inner());
        let mut problems = Vec::new();
        for (name, log) in &book.logs {
            if !book.maps.contains(&log.map) {
                problems.push((format!("logs.{name}.map"), format!("map {:?} was never written", log.map)));
            }
        }
        let manifest_path = self.dir.join(MANIFEST_FILE);
        if !problems.is_empty() {
            return Err(DatasetError::InvalidMany { path: manifest_path, problems });
        }
        let mut files = BTreeMap::new();
        for (rel, (entry, done)) in book.files {
            if !done {
                return Err(DatasetError::invalid(self.dir.join(rel), "", "its write did not complete"));
            }
            files.insert(rel, entry);
        }
        for (name, log) in &book.logs {
            for (_, token) in &log.scenes {
                let rel = scene_rel_path(name, token);
                if !files.contains_key(&rel) {
                    return Err(DatasetError::invalid(self.dir.join(rel), "", "its write did not complete"));
                }
            }
        }
        let mut splits: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut logs = BTreeMap::new();
        let mut scenes_per_split: BTreeMap<String, usize> = BTreeMap::new();
        let mut scenes = 0;
        for (name, mut log) in book.logs {
            log.scenes.sort();
            splits.entry(log.split.clone()).or_default().push(name.clone());
            *scenes_per_split.entry(log.split.clone()).or_default() += log.scenes.len();
            scenes += log.scenes.len();
            let tokens = log.scenes.into_iter().map(|(_, t)| t).collect();
            logs.insert(name, LogEntry { map: log.map, split: log.split, scenes: tokens });
        }
        if self.kept.is_some() {
            Self::remove_stale_sensors(&self.dir, &files)?;
        }
        let images = files.keys().filter(|k| k.starts_with("sensors/")).count();
        let manifest = Manifest {
            format: DATASET_FORMAT.to_string(),
            format_version: FORMAT_VERSION as u64,
            generator: self.generator,
            seed: self.seed,
            splits,
            counts: Counts {
                logs: logs.len(),
                scenes,
                scenes_per_split,
                frames: book.frames,
                unique_frames: book.frame_tokens.len(),
                images,
            },
            logs,
            maps: book.maps.into_iter().collect(),
            files,
        };
        for d in book.dirs.iter().rev() {
            if d.exists() {
                sync_dir(d)?;
            }
        }
        let bytes = manifest_bytes(&manifest_path, &manifest)?;
        atomic_write(&manifest_path, &bytes)?;
        sync_dir(&self.dir)?;
        Ok(manifest)
    }
}

/// Image kinds recognised by their signature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ImageKind {
    Png,
    Jpeg,
}

pub(crate) const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// The kind of an image by its first bytes.
pub(crate) fn image_kind(bytes: &[u8]) -> Option<ImageKind> {
    if bytes.starts_with(&PNG_SIGNATURE) {
        Some(ImageKind::Png)
    } else if bytes.starts_with(&[0xff, 0xd8, 0xff]) {
        Some(ImageKind::Jpeg)
    } else {
        None
    }
}
