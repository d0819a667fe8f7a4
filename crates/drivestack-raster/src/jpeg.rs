//! JPEG encoding of camera images: the format of real NAVSIM sensor blobs, and about 10× smaller than PNG on
//! the photo style's sensor noise (which PNG's lossless filters cannot compress).

use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};

/// The default JPEG quality of photo-style sensor images.
pub const DEFAULT_JPEG_QUALITY: u8 = 90;

/// Encodes `image` as baseline JPEG bytes at `quality` (1–100; values outside are clamped).
pub fn encode_jpeg(image: &RgbImage, quality: u8) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100)).write_image(
        image.as_raw(),
        image.width(),
        image.height(),
        ExtendedColorType::Rgb8,
    )?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_close_and_small() {
        let img = RgbImage::from_fn(64, 36, |x, y| image::Rgb([(x * 4) as u8, (y * 7) as u8, 128]));
        let bytes = encode_jpeg(&img, DEFAULT_JPEG_QUALITY).expect("encodes");
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "JPEG SOI marker");
        let back = image::load_from_memory(&bytes).expect("decodes").to_rgb8();
        assert_eq!(back.dimensions(), (64, 36));
        let err: f64 = img.as_raw().iter().zip(back.as_raw()).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
            / img.as_raw().len() as f64;
        assert!(err < 3.0, "mean absolute error {err}");
        // A lower quality gives a smaller file.
        assert!(encode_jpeg(&img, 30).expect("encodes").len() < bytes.len());
    }
}
