//! Image preprocessing against the torchvision reference.

use crate::common::*;
use drivestack_model::preprocess::{patchify, preprocess, resize_bicubic_aa, ImageProcessorConfig, RgbImage};

#[test]
fn resize_and_pixel_values_match_torchvision() {
    let r = reference();
    let cfg = ImageProcessorConfig::from_file(&reference_dir().join("processor/preprocessor_config.json"))
        .expect("processor config");
    assert_eq!(cfg.min_pixels, 4096);
    let (shape, hwc) = reference_ints("image_uint8_hwc");
    let img = RgbImage { height: shape[0], width: shape[1], data: hwc.iter().map(|&x| x as u8).collect() };

    // The decoded PNG equals the reference's decoded image.
    let decoded = RgbImage::open(&reference_dir().join("image.png")).expect("png");
    assert_eq!(decoded, img);

    let (_, tv) = reference_ints("image_resized_tv_uint8_chw");
    let ours = resize_bicubic_aa(&img, 160, 192);
    let worst = ours.iter().zip(&tv).map(|(&a, &b)| (a as i64 - b).abs()).max().expect("pixels");
    let exact = ours.iter().zip(&tv).filter(|(&a, &b)| a as i64 == b).count();
    eprintln!("resize: max level diff {worst}, {exact} / {} exact", tv.len());
    assert!(worst <= 1, "resize differs by {worst} levels");

    // pixel_values from the reference's resized image: within 1e-6.
    let tv_u8: Vec<u8> = tv.iter().map(|&x| x as u8).collect();
    let p = patchify(&tv_u8, 160, 192, &cfg).expect("patchify");
    assert_eq!(p.grid_thw, [1, 10, 12]);
    assert_eq!(p.num_tokens(2), 30);
    let err = max_abs_diff("pixel_values", &p.pixel_values, &r["pixel_values"]);
    eprintln!("pixel_values from the tv image: max err {err:e}");
    assert!(err <= 1e-6, "{err}");

    // The whole pipeline from the decoded image.
    let full = preprocess(&img, &cfg).expect("preprocess");
    assert_eq!(full.grid_thw, [1, 10, 12]);
    let err = max_abs_diff("pixel_values", &full.pixel_values, &r["pixel_values"]);
    assert!(err <= 1.0 / 127.5 + 1e-6, "{err}");
}
