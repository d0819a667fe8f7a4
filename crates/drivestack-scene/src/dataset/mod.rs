//! The versioned on-disk dataset format: an atomic writer, a streaming reader, a checker and summary statistics.
//!
//! # Layout
//!
//! A dataset is a directory:
//!
//! ```text
//! DIR/manifest.json                                 the index, written last
//! DIR/maps/<map name>.json                          one MapLayers per map, stored once
//! DIR/scenes/<log name>/<scene token>.json          one Scene per file
//! DIR/sensors/<log name>/<CAM_X>/<frame token>.png  sensor images (.png or .jpg), referenced by `Frame::images`
//! DIR/sensors/<log name>/<CAM_X>_teacher/<token>.png teacher renders, referenced by `Frame::teacher_images`
//! ```
//!
//! [`DatasetWriter::update`] rewrites a dataset in place but keeps `sensors/`: images whose bytes still match
//! the previous manifest can be taken over ([`DatasetWriter::reuse_image`]) instead of being rendered again.
//!
//! A directory without `manifest.json` is an incomplete dataset: the writer writes the manifest only in
//! [`DatasetWriter::finish`], after every other file, so an interrupted generation never looks complete.
//!
//! # Files
//!
//! Every JSON file carries its kind and the format version at the top level next to its payload:
//! `{"format":"drivestack-scene","format_version":1,"scene":{...}}`, `{"format":"drivestack-map",
//! "format_version":1,"map":{...}}`, and the manifest (`"format":"drivestack-dataset"`, see [`Manifest`]).
//! Scenes and maps are compact JSON, the manifest is pretty-printed; every file ends with a newline.
//! Readers accept exactly [`FORMAT_VERSION`]; a file of another version is refused with an error that says so.
//!
//! The manifest lists every file it owns (maps, scenes, images) with its size and an FNV-1a 64-bit checksum
//! ([`FileEntry`]): a cheap corruption check (not a cryptographic hash) that [`check`] verifies.
//!
//! # Guarantees
//!
//! - Atomic files: each file is written under a temporary name in its own directory, fsynced and renamed.
//! - Determinism: the same scenes and maps give byte-identical files, whatever the write order or thread count
//!   (no timestamps; every list of the manifest is sorted; maps are `BTreeMap`s).
//! - Errors name the file and, for parse errors, the field path inside it (`scene.frames[2].ego.pose`);
//!   truncated files are recognised as such ([`DatasetError`]).
//! - The writer refuses what [`check`] would flag in a single scene or map (non-finite numbers, a token that
//!   is not the current frame's, wrong frame counts, irregular timestamps, unsafe names, duplicate map ids), so a
//!   finished dataset is valid unless it was changed afterwards.
//!
//! # Checking
//!
//! [`check`] reports every problem it finds (it keeps going): manifest against files (missing, extra,
//! size and checksum), every map and scene parses, scene tokens against file names and current frames, frame
//! counts, timestamps, map references (roadblock and lane-connector ids), images (exist, PNG/JPEG signature
//! and trailer), frame tokens consistent across the dataset. Files outside `maps/`, `scenes/` and `sensors/`
//! (e.g. a resolved config written next to the data) are not the format's business and are ignored.

mod check;
mod envelope;
mod error;
mod fsutil;
mod manifest;
mod reader;
mod stats;
mod validate;
mod writer;

pub use check::{check, CheckReport, Problem};
pub use error::DatasetError;
pub use fsutil::{atomic_write, fnv1a64, write_atomically};
pub use manifest::{
    image_rel_path, map_rel_path, scene_rel_path, teacher_image_rel_path, Counts, FileEntry, LogEntry, Manifest,
    MANIFEST_FILE, TEACHER_DIR_SUFFIX,
};
pub use reader::Dataset;
pub use stats::{stats, AgentCount, DatasetStats, SpeedBin};
pub use validate::is_safe_name;
pub use writer::{DatasetWriter, ImageRole};

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// `format` of the manifest.
pub const DATASET_FORMAT: &str = "drivestack-dataset";
/// `format` of a scene file.
pub const SCENE_FORMAT: &str = "drivestack-scene";
/// `format` of a map file.
pub const MAP_FORMAT: &str = "drivestack-map";

/// Results of this module.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
