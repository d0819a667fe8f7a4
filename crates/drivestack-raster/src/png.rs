//! Atomic PNG writing: encode to a temporary file beside the target, fsync it, rename it over the target, and
//! fsync the directory, so that a reader never sees a half-written picture.

use crate::error::RasterError;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Encodes `image` as PNG bytes.
pub fn encode_png(image: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes).write_image(image.as_raw(), image.width(), image.height(), ExtendedColorType::Rgb8)?;
    Ok(bytes)
}

/// Writes `image` to `path` as a PNG atomically: the file at `path` is either the old one or the complete new
/// one. The temporary file (`.<name>.<pid>.<n>.tmp` in the same directory) is removed on failure.
pub fn save_png(path: impl AsRef<Path>, image: &RgbImage) -> Result<(), RasterError> {
    let path = path.as_ref();
    let name = path.file_name().ok_or_else(|| RasterError::NotAFile(path.to_path_buf()))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.{}.{}.tmp", name.to_string_lossy(), std::process::id(), n));
    let result = write_synced(&tmp, path, image).and_then(|()| {
        fs::rename(&tmp, path).map_err(|source| RasterError::Io {
            op: "renaming into",
            path: path.to_path_buf(),
            source,
        })
    });
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
        return result;
    }
    // Make the rename durable. Directories cannot be opened on every platform, so this is best effort.
    if let Ok(d) = File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

fn write_synced(tmp: &Path, target: &Path, image: &RgbImage) -> Result<(), RasterError> {
    let io = |op: &'static str| {
        let p = tmp.to_path_buf();
        move |source| RasterError::Io { op, path: p, source }
    };
    let file = File::create(tmp).map_err(io("creating"))?;
    let mut w = BufWriter::new(file);
    PngEncoder::new(&mut w)
        .write_image(image.as_raw(), image.width(), image.height(), ExtendedColorType::Rgb8)
        .map_err(|source| RasterError::Encode { path: target.to_path_buf(), source })?;
    w.flush().map_err(io("writing"))?;
    let file = w.into_inner().map_err(|e| RasterError::Io {
        op: "writing",
        path: tmp.to_path_buf(),
        source: e.into_error(),
    })?;
    file.sync_all().map_err(io("syncing"))?;
    Ok(())
}
