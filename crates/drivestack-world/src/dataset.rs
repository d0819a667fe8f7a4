//! A simulated world written as a dataset, with photo-style sensor images and teacher renders per frame.
//!
//! Images are rendered once per frame token (frames are shared by overlapping scenes) and referenced from every
//! scene frame that shows that frame: photo-style images in `Frame::images`
//! (`sensors/<log>/<CAM_X>/<frame token>.jpg`, or `.png` with [`PhotoFormat::Png`]), teacher renders in
//! `Frame::teacher_images` (`sensors/<log>/<CAM_X>_teacher/<frame token>.png`). Writing with
//! [`WriteMode::Update`] into an existing dataset updates it in place: maps and scenes are rewritten, images that
//! still match the previous manifest are kept, missing or corrupt ones are rendered again (see
//! `DatasetWriter::update`).
//!
//! ```no_run
//! use drivestack_world::dataset::{write_world_with, ImageOptions, WriteMode};
//! use drivestack_world::{apply_filter, generate_world, WorldConfig};
//! let cfg = WorldConfig::default();
//! let mut world = generate_world(&cfg, 1, 3, |_| ())?;
//! apply_filter(&mut world, &cfg, 1);
//! let images = ImageOptions::default_images();
//! let (manifest, counts) = write_world_with(&world, &cfg, 1, "data/world".as_ref(), WriteMode::Update, &images,
//!     |done, total| eprintln!("{done}/{total} frames"))?;
//! println!("{} scenes, {} images written, {} reused", manifest.counts.scenes, counts.written, counts.reused);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::generate::World;
use crate::WorldConfig;
use drivestack_raster::{
    encode_jpeg, encode_png, CameraRenderer, CameraStyle, PhotoStyle, Weather, DEFAULT_JPEG_QUALITY,
};
use drivestack_scene::dataset::{atomic_write, fnv1a64, DatasetError, DatasetWriter, ImageRole, Manifest};
use drivestack_scene::{Camera, CameraName, Frame, Map, Scene};
use image::RgbImage;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Name of the resolved configuration written next to a generated dataset.
pub const RESOLVED_CONFIG: &str = "world.toml";

/// Default photo size: 480 × 270 keeps NAVSIM's 16:9 at a quarter of 1920 × 1080 per side; photo shading cost
/// grows with the pixel count.
pub const DEFAULT_PHOTO_SIZE: (u32, u32) = (480, 270);
/// Default teacher size: RAP's 1920 × 1120 aspect at 512 px wide.
pub const DEFAULT_TEACHER_SIZE: (u32, u32) = (512, 300);

/// Why a world could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The dataset writer failed (I/O, an existing directory that is not a dataset, …).
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A log refers to a map the world does not hold.
    #[error("log {log} has no map")]
    MissingMap { log: String },
    /// An image could not be encoded.
    #[error("encoding {camera} of frame {frame}")]
    Encode {
        camera: CameraName,
        frame: String,
        #[source]
        source: image::ImageError,
    },
    /// The generator record could not be serialized.
    #[error("serializing the generator record: {0}")]
    Json(#[from] serde_json::Error),
}

/// Which images are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageSet {
    None,
    Photo,
    Teacher,
    All,
}

impl ImageSet {
    /// Whether photo-style images are written.
    pub fn photo(self) -> bool {
        matches!(self, ImageSet::Photo | ImageSet::All)
    }
    /// Whether teacher renders are written.
    pub fn teacher(self) -> bool {
        matches!(self, ImageSet::Teacher | ImageSet::All)
    }
}

/// The file format of photo-style sensor images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PhotoFormat {
    /// JPEG at quality 90, as NAVSIM's sensor blobs: much smaller than PNG on the photo style's noise.
    Jpg,
    /// Lossless PNG.
    Png,
}

impl PhotoFormat {
    /// The file extension.
    pub fn ext(self) -> &'static str {
        match self {
            PhotoFormat::Jpg => "jpg",
            PhotoFormat::Png => "png",
        }
    }

    fn encode(self, img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
        match self {
            PhotoFormat::Jpg => encode_jpeg(img, DEFAULT_JPEG_QUALITY),
            PhotoFormat::Png => encode_png(img),
        }
    }
}

/// What images to render for every frame. Stored in the manifest's `generator` (so that an update never reuses
/// images drawn under other options).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageOptions {
    /// Cameras with a photo-style image (empty: none).
    pub photo_cameras: Vec<CameraName>,
    /// (width, height) of the photo-style images.
    pub photo_size: (u32, u32),
    /// File format of the photo-style images (teacher renders are always PNG: they are training targets).
    pub photo_format: PhotoFormat,
    /// Cameras with a teacher render (empty: none).
    pub teacher_cameras: Vec<CameraName>,
    /// (width, height) of the teacher renders.
    pub teacher_size: (u32, u32),
}

impl ImageOptions {
    /// No images (what `bench generate` and `demo` write).
    pub fn none() -> Self {
        ImageOptions {
            photo_cameras: Vec::new(),
            photo_size: DEFAULT_PHOTO_SIZE,
            photo_format: PhotoFormat::Jpg,
            teacher_cameras: Vec::new(),
            teacher_size: DEFAULT_TEACHER_SIZE,
        }
    }
    /// The defaults of `drivestack generate`: photo images of all 8 cameras, a teacher render of CAM_F0.
    pub fn default_images() -> Self {
        ImageOptions {
            photo_cameras: CameraName::ALL.to_vec(),
            photo_size: DEFAULT_PHOTO_SIZE,
            photo_format: PhotoFormat::Jpg,
            teacher_cameras: vec![CameraName::F0],
            teacher_size: DEFAULT_TEACHER_SIZE,
        }
    }
    /// Whether no image at all is written.
    pub fn is_none(&self) -> bool {
        self.photo_cameras.is_empty() && self.teacher_cameras.is_empty()
    }
    /// The options of a selection: the cameras of the roles that `set` turns on (no photo cameras: all 8),
    /// deduplicated and sorted so that equal sets compare equal.
    pub fn select(
        set: ImageSet,
        photo_cameras: &[CameraName],
        photo_size: (u32, u32),
        photo_format: PhotoFormat,
        teacher_cameras: &[CameraName],
        teacher_size: (u32, u32),
    ) -> Self {
        let norm = |v: &[CameraName]| -> Vec<CameraName> {
            let mut v = v.to_vec();
            v.sort();
            v.dedup();
            v
        };
        let photo = if photo_cameras.is_empty() { Self::default_images().photo_cameras } else { norm(photo_cameras) };
        ImageOptions {
            photo_cameras: if set.photo() { photo } else { Vec::new() },
            photo_size,
            photo_format,
            teacher_cameras: if set.teacher() { norm(teacher_cameras) } else { Vec::new() },
            teacher_size,
        }
    }
}

/// How [`write_world_with`] treats an existing output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteMode {
    /// A new dataset; `overwrite` replaces an existing one entirely.
    Create { overwrite: bool },
    /// Update in place: rewrite maps and scenes, keep valid images (`DatasetWriter::update`).
    Update,
}

/// Image counts of one generation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ImageCounts {
    /// Distinct frames that have images.
    pub frames: usize,
    /// Images rendered and written.
    pub written: usize,
    /// Valid images of a previous run taken over.
    pub reused: usize,
}

/// Writes a simulated world as a dataset (maps once, scenes by split) plus the resolved config, without images.
pub fn write_world(
    world: &World,
    cfg: &WorldConfig,
    seed: u64,
    dir: &Path,
    overwrite: bool,
) -> Result<Manifest, WriteError> {
    let (manifest, _) =
        write_world_with(world, cfg, seed, dir, WriteMode::Create { overwrite }, &ImageOptions::none(), |_, _| ())?;
    Ok(manifest)
}

/// Writes a simulated world as a dataset with the images of `images` (rendered per distinct frame, in
/// parallel), plus the resolved config ([`RESOLVED_CONFIG`]). The manifest's `generator` records the seed, the
/// config, the image options (when there are images) and the scene filter's report (`world.filter`, when the
/// filter ran). `progress(done, total)` is called after each distinct frame's images (not at all without
/// images).
pub fn write_world_with(
    world: &World,
    cfg: &WorldConfig,
    seed: u64,
    dir: &Path,
    mode: WriteMode,
    images: &ImageOptions,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<(Manifest, ImageCounts), WriteError> {
    let mut generator = serde_json::json!({
        "generator": "drivestack-world",
        "version": env!("CARGO_PKG_VERSION"),
        "logs": world.logs.len(),
        "seed": seed,
        "config": cfg,
    });
    if !images.is_none() {
        generator["images"] = serde_json::to_value(images)?;
    }
    if let Some(f) = &world.filter {
        generator["filter"] = serde_json::to_value(f)?;
    }
    let writer = match mode {
        WriteMode::Create { overwrite } => DatasetWriter::create(dir, generator, Some(seed), overwrite)?,
        WriteMode::Update => DatasetWriter::update(dir, generator, Some(seed))?,
    };
    world.maps.par_iter().try_for_each(|m| writer.write_map(m))?;
    let (frame_images, counts) = write_images(world, seed, &writer, images, &progress)?;
    let split_of = |log: &str| -> &'static str {
        if world.splits.test.iter().any(|l| l == log) {
            "test"
        } else if world.splits.val.iter().any(|l| l == log) {
            "val"
        } else {
            "train"
        }
    };
    world.logs.par_iter().try_for_each(|log| {
        let split = split_of(&log.log_name);
        log.scenes.iter().try_for_each(|s| {
            if frame_images.is_empty() {
                return writer.write_scene(split, s);
            }
            let mut s = s.clone();
            for f in &mut s.frames {
                if let Some(fi) = frame_images.get(&f.token) {
                    f.images = fi.photo.clone();
                    f.teacher_images = fi.teacher.clone();
                }
            }
            writer.write_scene(split, &s)
        })
    })?;
    let manifest = writer.finish()?;
    atomic_write(&dir.join(RESOLVED_CONFIG), cfg.to_toml().as_bytes())?;
    Ok((manifest, counts))
}

/// The image paths of one frame.
#[derive(Debug, Default)]
struct FrameImages {
    photo: BTreeMap<CameraName, String>,
    teacher: BTreeMap<CameraName, String>,
}

/// One distinct frame to render: its log, map and a scene that holds it.
struct FrameJob<'a> {
    log_name: &'a str,
    map_index: usize,
    scene: &'a Scene,
    frame: &'a Frame,
}

/// Reused buffers of one rayon worker (fresh buffers per frame would fault in new pages every frame).
#[derive(Default)]
struct Renderers {
    photo: CameraRenderer,
    photo_out: Vec<RgbImage>,
    teacher: CameraRenderer,
    teacher_out: Vec<RgbImage>,
}

/// The one-frame scene the renderers draw for `frame` of `scene`: the frame alone (no history, no future), which
/// makes its pictures independent of the scene the frame was taken from. The dataset writer renders every
/// sensor image from it, and a trainer that renders a dataset without images in memory does the same.
pub fn frame_scene(scene: &Scene, frame: &Frame) -> Scene {
    Scene {
        token: frame.token.clone(),
        log_name: scene.log_name.clone(),
        map_name: scene.map_name.clone(),
        num_history_frames: 1,
        num_future_frames: 0,
        frames: vec![frame.clone()],
        cameras: scene.cameras.clone(),
        situations: Vec::new(),
    }
}

/// The seed of a frame's photo noise: derived from the frame token alone, so that a frame looks the same
/// whichever scene it is rendered for and however the work is split.
pub fn photo_seed(frame_token: &str) -> u64 {
    fnv1a64(frame_token.as_bytes())
}

/// The look (time of day, weather, exposure) of a log's photos: drawn once per log from the world seed and the
/// log name, so that consecutive frames of a log share their weather as a real drive would.
pub fn log_weather(world_seed: u64, log_name: &str) -> Weather {
    Weather::sample(fnv1a64(format!("{world_seed}/{log_name}").as_bytes()))
}

/// Renders (or reuses) the images of every distinct frame of the world. Returns frame token → paths.
fn write_images(
    world: &World,
    seed: u64,
    writer: &DatasetWriter,
    opts: &ImageOptions,
    progress: &(impl Fn(usize, usize) + Sync),
) -> Result<(BTreeMap<String, FrameImages>, ImageCounts), WriteError> {
    if opts.is_none() {
        return Ok((BTreeMap::new(), ImageCounts::default()));
    }
    let mut jobs: BTreeMap<&str, FrameJob<'_>> = BTreeMap::new();
    for log in &world.logs {
        for scene in &log.scenes {
            for frame in &scene.frames {
                jobs.entry(frame.token.as_str()).or_insert(FrameJob {
                    log_name: &log.log_name,
                    map_index: log.map_index,
                    scene,
                    frame,
                });
            }
        }
    }
    let jobs: Vec<FrameJob<'_>> = jobs.into_values().collect();
    let maps: Vec<Map> = world.maps.par_iter().map(|m| Map::new(m.clone())).collect();
    let weathers: BTreeMap<&str, Weather> =
        world.logs.iter().map(|l| (l.log_name.as_str(), log_weather(seed, &l.log_name))).collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let results: Vec<(String, FrameImages, usize, usize)> = jobs
        .par_iter()
        .map_init(Renderers::default, |r, job| {
            let map =
                maps.get(job.map_index).ok_or_else(|| WriteError::MissingMap { log: job.log_name.to_string() })?;
            let weather = weathers.get(job.log_name).cloned();
            let out = frame_images(job, map, weather, writer, opts, r);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            out.map(|(fi, w, u)| (job.frame.token.clone(), fi, w, u))
        })
        .collect::<Result<_, WriteError>>()?;
    let mut counts = ImageCounts { frames: results.len(), ..ImageCounts::default() };
    let mut all = BTreeMap::new();
    for (token, fi, written, reused) in results {
        counts.written += written;
        counts.reused += reused;
        all.insert(token, fi);
    }
    Ok((all, counts))
}

/// The images of one frame: reuses valid files, renders the others. Returns the paths and the numbers written
/// and reused.
fn frame_images(
    job: &FrameJob<'_>,
    map: &Map,
    weather: Option<Weather>,
    writer: &DatasetWriter,
    opts: &ImageOptions,
    r: &mut Renderers,
) -> Result<(FrameImages, usize, usize), WriteError> {
    let token = job.frame.token.as_str();
    let scene = frame_scene(job.scene, job.frame);
    let mut fi = FrameImages::default();
    let (mut written, mut reused) = (0, 0);
    let photo_style = CameraStyle::Photo(PhotoStyle { weather, ..PhotoStyle::default() });
    let teacher_style = CameraStyle::teacher();
    let passes = [
        (ImageRole::Sensor, &opts.photo_cameras, opts.photo_size, &photo_style, opts.photo_format),
        (ImageRole::Teacher, &opts.teacher_cameras, opts.teacher_size, &teacher_style, PhotoFormat::Png),
    ];
    for (role, names, size, style, format) in passes {
        let mut todo: Vec<Camera> = Vec::new();
        for cam in scene.cameras.iter().filter(|c| names.contains(&c.name)) {
            match writer.reuse_image(role, job.log_name, cam.name, token, format.ext())? {
                Some(rel) => {
                    reused += 1;
                    insert(&mut fi, role, cam.name, rel);
                }
                None => todo.push(cam.clone()),
            }
        }
        if todo.is_empty() {
            continue;
        }
        let (renderer, out) = match role {
            ImageRole::Sensor => (&mut r.photo, &mut r.photo_out),
            ImageRole::Teacher => (&mut r.teacher, &mut r.teacher_out),
        };
        renderer.render(&scene, map, &todo, style, size, photo_seed(token), out);
        for (cam, img) in todo.iter().zip(out.iter()) {
            let bytes = format.encode(img).map_err(|source| WriteError::Encode {
                camera: cam.name,
                frame: token.to_string(),
                source,
            })?;
            let rel = writer.write_role_image(role, job.log_name, cam.name, token, &bytes)?;
            written += 1;
            insert(&mut fi, role, cam.name, rel);
        }
    }
    Ok((fi, written, reused))
}

fn insert(fi: &mut FrameImages, role: ImageRole, cam: CameraName, rel: String) {
    match role {
        ImageRole::Sensor => fi.photo.insert(cam, rel),
        ImageRole::Teacher => fi.teacher.insert(cam, rel),
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate_world;
    use drivestack_scene::dataset::{check, Dataset};
    use std::collections::BTreeSet;

    /// A short 2-log world (fast in debug builds).
    fn small_world() -> (WorldConfig, World) {
        let cfg = WorldConfig { log_duration_s: 9.0, warmup_s: 2.0, maps: 1, ..WorldConfig::default() };
        let world = generate_world(&cfg, 5, 2, |_| ()).expect("the small world simulates");
        (cfg, world)
    }

    /// Small images so that the test stays quick: photos of two cameras, a teacher render of CAM_F0.
    fn small_images() -> ImageOptions {
        ImageOptions {
            photo_cameras: vec![CameraName::F0, CameraName::L0],
            photo_size: (64, 36),
            photo_format: PhotoFormat::Jpg,
            teacher_cameras: vec![CameraName::F0],
            teacher_size: (64, 38),
        }
    }

    /// Every file under `sensors/` with its bytes.
    fn sensor_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
        let mut out = BTreeMap::new();
        let mut stack = vec![dir.join("sensors")];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).expect("sensors/ is readable").flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p.strip_prefix(dir).expect("under dir").to_string_lossy().replace('\\', "/");
                    out.insert(rel, std::fs::read(&p).expect("readable"));
                }
            }
        }
        out
    }

    #[test]
    fn images_are_written_checked_and_repaired_incrementally() {
        let (cfg, world) = small_world();
        let opts = small_images();
        let tmp = tempfile::tempdir().expect("temp dir");
        let dir = tmp.path().join("data");
        let create = WriteMode::Create { overwrite: false };
        let (manifest, counts) = write_world_with(&world, &cfg, 5, &dir, create, &opts, |_, _| ()).expect("writes");
        let frames: BTreeSet<&str> = world.scenes().flat_map(|s| s.frames.iter().map(|f| f.token.as_str())).collect();
        assert_eq!(manifest.counts.logs, 2);
        assert_eq!(counts.frames, frames.len());
        assert_eq!(counts.written, 3 * frames.len(), "2 photos and 1 teacher render per distinct frame");
        assert_eq!(counts.reused, 0);
        assert_eq!(manifest.counts.images, counts.written);
        let report = check(&dir);
        assert!(report.problems.is_empty(), "{report}");
        assert_eq!(report.images_checked, counts.written);

        // Every scene frame references its frame's images, which decode at the requested sizes.
        let ds = Dataset::open(&dir).expect("opens");
        let mut scenes = 0;
        for s in world.scenes() {
            let stored = ds.scene(&s.token).expect("scene reads");
            for f in &stored.frames {
                let photos: Vec<CameraName> = f.images.keys().copied().collect();
                assert_eq!(photos, vec![CameraName::F0, CameraName::L0], "frame {}", f.token);
                assert_eq!(f.teacher_images.keys().copied().collect::<Vec<_>>(), vec![CameraName::F0]);
                assert_eq!(f.images[&CameraName::F0], format!("sensors/{}/CAM_F0/{}.jpg", s.log_name, f.token));
                assert_eq!(
                    f.teacher_images[&CameraName::F0],
                    format!("sensors/{}/CAM_F0_teacher/{}.png", s.log_name, f.token)
                );
            }
            scenes += 1;
        }
        assert!(scenes > 0);
        let originals = sensor_files(&dir);
        assert_eq!(originals.len(), counts.written);
        let (teacher_rel, teacher_bytes) =
            originals.iter().find(|(k, _)| k.contains("CAM_F0_teacher")).expect("a teacher render");
        let teacher = image::load_from_memory(teacher_bytes).expect("decodes");
        assert_eq!((teacher.width(), teacher.height()), (64, 38), "{teacher_rel}");
        let (photo_rel, photo_bytes) = originals.iter().find(|(k, _)| k.contains("/CAM_L0/")).expect("a photo image");
        let photo = image::load_from_memory(photo_bytes).expect("decodes");
        assert_eq!((photo.width(), photo.height()), (64, 36), "{photo_rel}");

        // Same seed, same bytes (every file, the manifest included).
        let dir2 = tmp.path().join("again");
        write_world_with(&world, &cfg, 5, &dir2, create, &opts, |_, _| ()).expect("writes again");
        assert_eq!(sensor_files(&dir2), originals);
        assert_eq!(
            std::fs::read(dir.join("manifest.json")).expect("manifest"),
            std::fs::read(dir2.join("manifest.json")).expect("manifest")
        );

        // Damage three images: delete one, truncate a photo and a teacher render.
        let names: Vec<&String> = originals.keys().collect();
        let deleted = names[1].clone();
        let truncated = names.iter().find(|k| k.contains("/CAM_L0/")).map(|k| (*k).clone()).expect("a photo");
        let truncated_teacher =
            names.iter().rev().find(|k| k.contains("_teacher/")).map(|k| (*k).clone()).expect("a teacher render");
        assert_ne!(deleted, truncated);
        std::fs::remove_file(dir.join(&deleted)).expect("delete");
        for rel in [&truncated, &truncated_teacher] {
            let b = &originals[rel];
            std::fs::write(dir.join(rel), &b[..b.len() / 2]).expect("truncate");
        }
        let damaged: BTreeSet<&String> = [&deleted, &truncated, &truncated_teacher].into_iter().collect();
        let report = check(&dir);
        for rel in &damaged {
            assert!(
                report.problems.iter().any(|p| p.file == **rel || p.message.contains(rel.as_str())),
                "{rel} is not reported: {report}"
            );
        }
        for p in &report.problems {
            let names_other = originals.keys().any(|k| !damaged.contains(k) && (p.file == *k));
            assert!(!names_other, "an intact image is reported: {p}");
        }

        // Re-running repairs exactly the damaged files and reuses the others.
        let (_, counts) =
            write_world_with(&world, &cfg, 5, &dir, WriteMode::Update, &opts, |_, _| ()).expect("updates");
        assert_eq!(counts.written, 3, "only the damaged images are rendered again");
        assert_eq!(counts.reused, originals.len() - 3);
        assert_eq!(sensor_files(&dir), originals, "the repaired files equal the originals byte for byte");
        let report = check(&dir);
        assert!(report.problems.is_empty(), "{report}");

        // Other options draw other pictures under the same names: nothing is reused, stale images are removed.
        let teacher_only = ImageOptions { photo_cameras: Vec::new(), teacher_size: (48, 28), ..opts.clone() };
        let (m, counts) =
            write_world_with(&world, &cfg, 5, &dir, WriteMode::Update, &teacher_only, |_, _| ()).expect("updates");
        assert_eq!((counts.written, counts.reused), (frames.len(), 0));
        assert_eq!(m.counts.images, frames.len());
        assert!(sensor_files(&dir).keys().all(|k| k.contains("_teacher/")), "photo images are left over");
        let report = check(&dir);
        assert!(report.problems.is_empty(), "{report}");

        // An update never takes over a directory that is not a dataset.
        let other = tmp.path().join("other");
        std::fs::create_dir_all(&other).expect("mkdir");
        std::fs::write(other.join("notes.txt"), b"mine").expect("write");
        assert!(write_world_with(&world, &cfg, 5, &other, WriteMode::Update, &opts, |_, _| ()).is_err());
        assert_eq!(std::fs::read(other.join("notes.txt")).expect("still there"), b"mine");
    }

    #[test]
    fn without_images_nothing_is_rendered() {
        let (cfg, world) = small_world();
        let tmp = tempfile::tempdir().expect("temp dir");
        let m = write_world(&world, &cfg, 5, tmp.path(), false).expect("writes");
        assert_eq!(m.counts.images, 0);
        assert!(!tmp.path().join("sensors").exists());
        assert!(m.generator.get("images").is_none(), "bench and demo manifests keep their generator");
    }

    /// Regenerates `docs/teacher_vs_photo.png`: teacher render (left) and photo-style image (right) of CAM_F0
    /// for frames of four generated logs, drawn exactly as `generate` draws them (per-log weather, per-frame
    /// noise seed). Run with `cargo test -p drivestack-world --lib docs_picture -- --ignored`.
    #[test]
    #[ignore = "writes the documentation picture"]
    fn docs_picture() {
        let cfg = WorldConfig { log_duration_s: 12.0, ..WorldConfig::default() };
        let world = generate_world(&cfg, 1, 4, |_| ()).expect("simulates");
        let mut tiles = Vec::new();
        for log in &world.logs {
            let scene = &log.scenes[log.scenes.len() / 2];
            let map = Map::new(world.maps[log.map_index].clone());
            let cam = scene.camera(CameraName::F0).expect("CAM_F0");
            let token = &scene.current_frame().token;
            let photo = CameraStyle::Photo(PhotoStyle {
                weather: Some(log_weather(1, &log.log_name)),
                ..PhotoStyle::default()
            });
            for style in [CameraStyle::teacher(), photo] {
                tiles.push(drivestack_raster::render_camera(scene, &map, cam, &style, (512, 300), photo_seed(token)));
            }
        }
        let picture = drivestack_raster::grid(&tiles, 2, 6);
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/teacher_vs_photo.png");
        drivestack_raster::save_png(&path, &picture).expect("writes the picture");
    }

    #[test]
    fn photo_seed_depends_on_the_frame_token_only() {
        // A fixed value: every dataset's photo noise follows from it, so a change must be deliberate.
        assert_eq!(photo_seed("00000000000000ab"), 0xc1eb_21fb_47d7_3b62);
        assert_ne!(photo_seed("00000000000000ab"), photo_seed("00000000000000ac"));
    }

    #[test]
    fn image_selection_normalizes_cameras() {
        use CameraName::{F0, R0};
        let o = ImageOptions::select(ImageSet::Photo, &[R0, F0, R0], (320, 180), PhotoFormat::Jpg, &[F0], (1, 1));
        assert_eq!(o.photo_cameras, vec![F0, R0]);
        assert!(o.teacher_cameras.is_empty());
        let all =
            ImageOptions::select(ImageSet::All, &[], DEFAULT_PHOTO_SIZE, PhotoFormat::Jpg, &[F0], DEFAULT_TEACHER_SIZE);
        assert_eq!(all, ImageOptions::default_images());
        assert!(ImageOptions::select(ImageSet::None, &[], (16, 16), PhotoFormat::Png, &[F0], (16, 16)).is_none());
    }

    /// The documented config file must stay equal to the built-in defaults.
    #[test]
    fn shipped_config_is_the_default() {
        let text = include_str!("../../../configs/world.toml");
        let cfg = WorldConfig::from_toml(text).expect("configs/world.toml parses");
        assert_eq!(cfg, WorldConfig::default(), "configs/world.toml differs from WorldConfig::default()");
    }
}
