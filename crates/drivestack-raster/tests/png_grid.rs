//! Atomic PNG writing and contact sheets.

use drivestack_raster::{grid, save_png, RasterError};
use image::{Rgb, RgbImage};

fn sample(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| Rgb([(x * 7) as u8, (y * 13) as u8, ((x + y) * 3) as u8]))
}

fn names(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("list dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn save_png_writes_a_decodable_file_and_leaves_no_temporary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("scene.png");
    let img = sample(37, 21);
    save_png(&path, &img).expect("save");
    let back = image::open(&path).expect("decode").to_rgb8();
    assert!(back == img, "pixels survive the round trip");
    assert_eq!(names(dir.path()), vec!["scene.png"]);
    // Overwriting replaces the file whole.
    let img2 = sample(5, 9);
    save_png(&path, &img2).expect("overwrite");
    assert!(image::open(&path).expect("decode").to_rgb8() == img2);
    assert_eq!(names(dir.path()), vec!["scene.png"]);
    // The grid of both.
    let sheet = grid(&[img, img2], 2, 4);
    assert_eq!(sheet.dimensions(), (2 * 37 + 3 * 4, 21 + 2 * 4));
    save_png(dir.path().join("sheet.png"), &sheet).expect("save grid");
    assert_eq!(names(dir.path()), vec!["scene.png", "sheet.png"]);
}

#[test]
fn save_png_failures_are_errors_and_clean_up() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("no/such/dir/x.png");
    assert!(matches!(save_png(&missing, &sample(4, 4)), Err(RasterError::Io { .. })));
    // A zero-sized image cannot be a PNG: an encode error, and the temporary file is gone.
    let path = dir.path().join("empty.png");
    let err = save_png(&path, &RgbImage::new(0, 0)).expect_err("zero size");
    assert!(matches!(err, RasterError::Encode { .. }), "{err}");
    assert!(names(dir.path()).is_empty(), "{:?}", names(dir.path()));
    assert!(matches!(save_png(dir.path().join(".."), &sample(2, 2)), Err(RasterError::NotAFile(_))));
}
