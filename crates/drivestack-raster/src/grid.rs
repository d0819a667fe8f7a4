//! Contact sheets: images laid out in a grid.

use image::{Rgb, RgbImage};

/// Colour of the padding and of the unused part of cells.
pub const GRID_BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// Lays `images` out row by row in `columns` columns (at least 1, at most the number of images) with `padding`
/// pixels around and between cells. Every cell has the size of the largest image; smaller images sit in the
/// top-left corner of their cell. The result is `c·W + (c+1)·padding` wide and `r·H + (r+1)·padding` high for
/// `c` columns, `r` rows and cells of `W × H`; with no images it is a `max(padding, 1)` square of background.
pub fn grid(images: &[RgbImage], columns: usize, padding: u32) -> RgbImage {
    if images.is_empty() {
        let s = padding.max(1);
        return RgbImage::from_pixel(s, s, GRID_BACKGROUND);
    }
    let cols = columns.clamp(1, images.len());
    let rows = images.len().div_ceil(cols);
    let cell_w = images.iter().map(|i| i.width()).max().unwrap_or(0);
    let cell_h = images.iter().map(|i| i.height()).max().unwrap_or(0);
    let width = cols as u32 * cell_w + (cols as u32 + 1) * padding;
    let height = rows as u32 * cell_h + (rows as u32 + 1) * padding;
    let mut out = RgbImage::from_pixel(width.max(1), height.max(1), GRID_BACKGROUND);
    for (k, img) in images.iter().enumerate() {
        let (col, row) = ((k % cols) as u32, (k / cols) as u32);
        let x = padding + col * (cell_w + padding);
        let y = padding + row * (cell_h + padding);
        crate::canvas::blit(&mut out, img, x as i64, y as i64);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimensions_and_placement() {
        let a = RgbImage::from_pixel(10, 6, Rgb([255, 0, 0]));
        let b = RgbImage::from_pixel(8, 9, Rgb([0, 255, 0]));
        let c = RgbImage::from_pixel(4, 4, Rgb([0, 0, 255]));
        let g = grid(&[a.clone(), b, c], 2, 3);
        // 2 columns × 2 rows of 10 × 9 cells.
        assert_eq!(g.dimensions(), (2 * 10 + 3 * 3, 2 * 9 + 3 * 3));
        assert_eq!(g.get_pixel(3, 3).0, [255, 0, 0], "first image at (padding, padding)");
        assert_eq!(g.get_pixel(3, 3 + 6).0, GRID_BACKGROUND.0, "below the shorter first image");
        assert_eq!(g.get_pixel(3 + 10 + 3, 3).0, [0, 255, 0], "second image in column 2");
        assert_eq!(g.get_pixel(3, 3 + 9 + 3).0, [0, 0, 255], "third image starts row 2");
        assert_eq!(g.get_pixel(0, 0).0, GRID_BACKGROUND.0);
        // More columns than images: one row.
        assert_eq!(grid(&[a.clone(), a.clone()], 5, 0).dimensions(), (20, 6));
        // Zero columns count as one.
        assert_eq!(grid(&[a.clone(), a], 0, 1).dimensions(), (12, 15));
        assert_eq!(grid(&[], 3, 4).dimensions(), (4, 4));
    }
}
