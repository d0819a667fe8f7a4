//! PNG encoding and atomic PNG writing, so that a reader never sees a half-written picture.

use crate::error::RasterError;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use std::path::Path;

/// Encodes `image` as PNG bytes.
pub fn encode_png(image: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes).write_image(image.as_raw(), image.width(), image.height(), ExtendedColorType::Rgb8)?;
    Ok(bytes)
}

/// Writes `image` to `path` as a PNG atomically (the workspace's one writer,
/// `drivestack_scene::dataset::write_atomically`): the file at `path` is either the old one or the complete new
/// one.
pub fn save_png(path: impl AsRef<Path>, image: &RgbImage) -> Result<(), RasterError> {
    let path = path.as_ref();
    if path.file_name().is_none() {
        return Err(RasterError::NotAFile(path.to_path_buf()));
    }
    let bytes = encode_png(image).map_err(|source| RasterError::Encode { path: path.to_path_buf(), source })?;
    drivestack_scene::dataset::write_atomically(path, &bytes).map_err(|source| RasterError::Io {
        op: "writing",
        path: path.to_path_buf(),
        source,
    })
}
