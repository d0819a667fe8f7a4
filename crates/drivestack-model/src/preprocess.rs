//! Image preprocessing of `Qwen2VLImageProcessor` with its default torchvision backend (spec §1): smart_resize
//! (Python's round-half-even), the uint8 fixed-point antialiased bicubic resize that torchvision runs on CPU
//! (bit-exact with the reference recipe), normalisation, and the merge-block patch order of `pixel_values`.

use std::path::Path;

use serde_json::Value;

use crate::error::{ModelError, Result};
use crate::weights::HostTensor;

/// `preprocessor_config.json` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageProcessorConfig {
    /// Spatial patch size `P`.
    pub patch_size: usize,
    /// Temporal patch size `TP` (the frame is duplicated this many times).
    pub temporal_patch_size: usize,
    /// Merge size `M`.
    pub merge_size: usize,
    /// Fewest pixels after resizing (`size.shortest_edge`).
    pub min_pixels: usize,
    /// Most pixels after resizing (`size.longest_edge`).
    pub max_pixels: usize,
    /// Per-channel mean (on the 0..1 scale).
    pub image_mean: [f32; 3],
    /// Per-channel std (on the 0..1 scale).
    pub image_std: [f32; 3],
}

impl Default for ImageProcessorConfig {
    /// The real Qwen3-VL processor settings.
    fn default() -> Self {
        ImageProcessorConfig {
            patch_size: 16,
            temporal_patch_size: 2,
            merge_size: 2,
            min_pixels: 65_536,
            max_pixels: 16_777_216,
            image_mean: [0.5; 3],
            image_std: [0.5; 3],
        }
    }
}

impl ImageProcessorConfig {
    /// Reads `preprocessor_config.json`; absent fields keep the real defaults.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
        let v: Value = serde_json::from_str(&text)
            .map_err(|e| ModelError::Config { path: path.to_path_buf(), message: format!("invalid JSON: {e}") })?;
        let mut c = Self::default();
        let num = |v: &Value, key: &str| v.get(key).and_then(Value::as_u64).map(|x| x as usize);
        if let Some(x) = num(&v, "patch_size") {
            c.patch_size = x;
        }
        if let Some(x) = num(&v, "temporal_patch_size") {
            c.temporal_patch_size = x;
        }
        if let Some(x) = num(&v, "merge_size") {
            c.merge_size = x;
        }
        if let Some(size) = v.get("size") {
            if let Some(x) = num(size, "shortest_edge") {
                c.min_pixels = x;
            }
            if let Some(x) = num(size, "longest_edge") {
                c.max_pixels = x;
            }
        }
        if let Some(x) = num(&v, "min_pixels") {
            c.min_pixels = x;
        }
        if let Some(x) = num(&v, "max_pixels") {
            c.max_pixels = x;
        }
        let triple = |key: &str| -> Option<[f32; 3]> {
            let a = v.get(key)?.as_array()?;
            if a.len() != 3 {
                return None;
            }
            Some([a[0].as_f64()? as f32, a[1].as_f64()? as f32, a[2].as_f64()? as f32])
        };
        if let Some(m) = triple("image_mean") {
            c.image_mean = m;
        }
        if let Some(s) = triple("image_std") {
            c.image_std = s;
        }
        if c.patch_size == 0 || c.merge_size == 0 || c.temporal_patch_size == 0 {
            return Err(ModelError::Config {
                path: path.to_path_buf(),
                message: "patch sizes must be positive".into(),
            });
        }
        Ok(c)
    }
}

/// An RGB uint8 image, row-major HWC.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// `height * width * 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Decodes a PNG / JPEG file to RGB (alpha dropped, as `convert("RGB")`).
    pub fn open(path: &Path) -> Result<Self> {
        let img = image::open(path).map_err(|e| ModelError::Image(format!("{}: {e}", path.display())))?.to_rgb8();
        Ok(RgbImage { height: img.height() as usize, width: img.width() as usize, data: img.into_raw() })
    }
}

/// Python's `round` (half to even).
pub fn round_half_even(x: f64) -> f64 {
    let r = x.round();
    if (x - x.trunc()).abs() == 0.5 {
        2.0 * (x / 2.0).round()
    } else {
        r
    }
}

/// `smart_resize`: the target `(height, width)`, multiples of `factor` with a pixel count in
/// `[min_pixels, max_pixels]` and the aspect ratio kept as well as possible.
pub fn smart_resize(h: usize, w: usize, factor: usize, min_pixels: usize, max_pixels: usize) -> Result<(usize, usize)> {
    if h == 0 || w == 0 {
        return Err(ModelError::Image("empty image".into()));
    }
    let (hf, wf, f) = (h as f64, w as f64, factor as f64);
    if hf.max(wf) / hf.min(wf) > 200.0 {
        return Err(ModelError::Image(format!("aspect ratio of {h}x{w} is over 200")));
    }
    let mut hb = (round_half_even(hf / f) * f) as usize;
    let mut wb = (round_half_even(wf / f) * f) as usize;
    if hb * wb > max_pixels {
        let beta = (hf * wf / max_pixels as f64).sqrt();
        hb = factor.max(((hf / beta / f).floor() * f) as usize);
        wb = factor.max(((wf / beta / f).floor() * f) as usize);
    } else if hb * wb < min_pixels {
        let beta = (min_pixels as f64 / (hf * wf)).sqrt();
        hb = ((hf * beta / f).ceil() * f) as usize;
        wb = ((wf * beta / f).ceil() * f) as usize;
    }
    Ok((hb, wb))
}

fn cubic(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// Fixed-point antialiased bicubic weights of one axis: per output index `(first input index, int weights)`,
/// and the precision in bits.
fn axis_weights(n_in: usize, n_out: usize) -> (Vec<(usize, Vec<i64>)>, u32) {
    let scale = n_in as f64 / n_out as f64;
    let fs = scale.max(1.0);
    let support = 2.0 * fs;
    let mut rows = Vec::with_capacity(n_out);
    let mut wmax = 0.0f64;
    for i in 0..n_out {
        let c = (i as f64 + 0.5) * scale;
        let lo = ((c - support + 0.5) as i64).max(0) as usize;
        let hi = ((c + support + 0.5) as i64).min(n_in as i64).max(0) as usize;
        let w: Vec<f64> = (lo..hi).map(|j| cubic((j as f64 - c + 0.5) / fs)).collect();
        let sum: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|x| if sum != 0.0 { x / sum } else { 0.0 }).collect();
        wmax = w.iter().copied().fold(wmax, f64::max);
        rows.push((lo, w));
    }
    let mut p: u32 = 0;
    while p < 22 && ((0.5 + wmax * (1u64 << (p + 1)) as f64) as i64) < (1 << 15) {
        p += 1;
    }
    let scale_p = (1u64 << p) as f64;
    let rows = rows
        .into_iter()
        .map(|(lo, w)| {
            let wi =
                w.iter()
                    .map(|&x| {
                        if x >= 0.0 {
                            (0.5 + x * scale_p).floor() as i64
                        } else {
                            -((0.5 - x * scale_p).floor() as i64)
                        }
                    })
                    .collect();
            (lo, wi)
        })
        .collect();
    (rows, p)
}

fn round_shift(acc: i64, p: u32) -> u8 {
    let v = if p == 0 { acc } else { (acc + (1i64 << (p - 1))) >> p };
    v.clamp(0, 255) as u8
}

/// torchvision `resize(uint8, BICUBIC, antialias=True)` on CPU: returns CHW uint8 `[3, out_h, out_w]`.
/// Horizontal pass first, then vertical, each in integer arithmetic with rounding and clamping.
pub fn resize_bicubic_aa(img: &RgbImage, out_h: usize, out_w: usize) -> Vec<u8> {
    let (h, w) = (img.height, img.width);
    // Channel-planar copy.
    let mut planes = vec![vec![0u8; h * w]; 3];
    for y in 0..h {
        for x in 0..w {
            for (c, plane) in planes.iter_mut().enumerate() {
                plane[y * w + x] = img.data[(y * w + x) * 3 + c];
            }
        }
    }
    let mut out = Vec::with_capacity(3 * out_h * out_w);
    for plane in planes {
        let horiz = if out_w != w {
            let (rows, p) = axis_weights(w, out_w);
            let mut t = vec![0u8; h * out_w];
            for y in 0..h {
                for (xo, (lo, wi)) in rows.iter().enumerate() {
                    let acc: i64 = wi.iter().enumerate().map(|(k, &c)| c * plane[y * w + lo + k] as i64).sum();
                    t[y * out_w + xo] = round_shift(acc, p);
                }
            }
            t
        } else {
            plane
        };
        let vert = if out_h != h {
            let (rows, p) = axis_weights(h, out_h);
            let mut t = vec![0u8; out_h * out_w];
            for (yo, (lo, wi)) in rows.iter().enumerate() {
                for x in 0..out_w {
                    let acc: i64 = wi.iter().enumerate().map(|(k, &c)| c * horiz[(lo + k) * out_w + x] as i64).sum();
                    t[yo * out_w + x] = round_shift(acc, p);
                }
            }
            t
        } else {
            horiz
        };
        out.extend(vert);
    }
    out
}

/// A preprocessed image: `pixel_values` `[grid_h*grid_w, C*TP*P*P]` and its `(1, grid_h, grid_w)` grid.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessedImage {
    /// Patch rows in merge-block order.
    pub pixel_values: HostTensor,
    /// `(t, h, w)` in patches.
    pub grid_thw: [usize; 3],
}

impl ProcessedImage {
    /// LLM tokens this image takes (`t*h*w / M²`).
    pub fn num_tokens(&self, merge: usize) -> usize {
        self.grid_thw[0] * self.grid_thw[1] * self.grid_thw[2] / (merge * merge)
    }
}

/// Normalises a CHW uint8 image and cuts it into patches in merge-block order, the frame duplicated `TP` times.
pub fn patchify(chw: &[u8], h: usize, w: usize, c: &ImageProcessorConfig) -> Result<ProcessedImage> {
    let (p, m, tp) = (c.patch_size, c.merge_size, c.temporal_patch_size);
    if !h.is_multiple_of(p * m) || !w.is_multiple_of(p * m) || chw.len() != 3 * h * w {
        return Err(ModelError::Image(format!("a {h}x{w} image is not a multiple of {}", p * m)));
    }
    let (gh, gw) = (h / p, w / p);
    let scale: [f32; 3] = [255.0 * c.image_std[0], 255.0 * c.image_std[1], 255.0 * c.image_std[2]];
    let shift: [f32; 3] = [255.0 * c.image_mean[0], 255.0 * c.image_mean[1], 255.0 * c.image_mean[2]];
    let dim = 3 * tp * p * p;
    let mut data = Vec::with_capacity(gh * gw * dim);
    for br in 0..gh / m {
        for bc in 0..gw / m {
            for r in 0..m {
                for cc in 0..m {
                    let (y0, x0) = ((br * m + r) * p, (bc * m + cc) * p);
                    for ch in 0..3 {
                        for _ in 0..tp {
                            for py in 0..p {
                                for px in 0..p {
                                    let v = chw[(ch * h + y0 + py) * w + x0 + px] as f32;
                                    data.push((v - shift[ch]) / scale[ch]);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(ProcessedImage { pixel_values: HostTensor::new(vec![gh * gw, dim], data), grid_thw: [1, gh, gw] })
}

/// The whole pipeline: smart_resize, antialiased bicubic resize, normalise, patchify.
pub fn preprocess(img: &RgbImage, c: &ImageProcessorConfig) -> Result<ProcessedImage> {
    let factor = c.patch_size * c.merge_size;
    let (h, w) = smart_resize(img.height, img.width, factor, c.min_pixels, c.max_pixels)?;
    let chw = resize_bicubic_aa(img, h, w);
    patchify(&chw, h, w, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_half_even_matches_python() {
        for (x, want) in [(0.5, 0.0), (1.5, 2.0), (2.5, 2.0), (4.6875, 5.0), (6.25, 6.0), (-0.5, -0.0), (3.5, 4.0)] {
            assert_eq!(round_half_even(x), want, "{x}");
        }
    }

    #[test]
    fn smart_resize_branches() {
        assert_eq!(smart_resize(150, 200, 32, 4096, 16_777_216).expect("ok"), (160, 192));
        // The real min_pixels (65536) takes the ceil branch.
        assert_eq!(smart_resize(150, 200, 32, 65_536, 16_777_216).expect("ok"), (224, 320));
        // 80 / 32 = 2.5 rounds to 2 (even), 48 / 32 = 1.5 rounds to 2.
        assert_eq!(smart_resize(80, 48, 32, 1, 1 << 30).expect("ok"), (64, 64));
        // Over max_pixels: floor branch.
        let (h, w) = smart_resize(4000, 3000, 32, 1, 1_000_000).expect("ok");
        assert!(h * w <= 1_000_000 && h % 32 == 0 && w % 32 == 0, "{h}x{w}");
        assert_eq!((h, w), (1152, 864));
        assert!(smart_resize(10, 4000, 32, 1, 1 << 30).is_err());
    }

    #[test]
    fn resize_to_the_same_size_is_the_identity_and_constant_stays_constant() {
        let img = RgbImage { height: 4, width: 5, data: (0..60).map(|i| (i * 4) as u8).collect() };
        let out = resize_bicubic_aa(&img, 4, 5);
        for y in 0..4 {
            for x in 0..5 {
                for c in 0..3 {
                    assert_eq!(out[(c * 4 + y) * 5 + x], img.data[(y * 5 + x) * 3 + c]);
                }
            }
        }
        let flat = RgbImage { height: 37, width: 23, data: vec![77; 37 * 23 * 3] };
        assert!(resize_bicubic_aa(&flat, 64, 16).iter().all(|&v| v == 77));
    }
}
