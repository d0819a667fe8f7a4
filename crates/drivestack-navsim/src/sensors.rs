//! Sensor blobs, loaded lazily: a camera image is read and decoded only when asked for; a missing or undecodable
//! file is an error naming its path.

use crate::error::{NavsimError, Result};
use std::path::{Path, PathBuf};

/// A camera image reference under `sensor_blobs/<split>/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LazyImage {
    pub path: PathBuf,
}

/// A decoded RGB image (row-major, 3 bytes per pixel), like navsim's `(H, W, 3)` uint8 array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl RgbImage {
    /// Mean colour per channel.
    pub fn mean_rgb(&self) -> [f64; 3] {
        let n = (self.width as usize * self.height as usize).max(1) as f64;
        let mut s = [0.0; 3];
        for p in self.pixels.chunks_exact(3) {
            for c in 0..3 {
                s[c] += p[c] as f64;
            }
        }
        s.map(|x| x / n)
    }
}

impl LazyImage {
    /// `sensor_root` is `sensor_blobs/<split>/`; `rel` the log's `data_path`.
    pub fn new(sensor_root: &Path, rel: &str) -> Self {
        LazyImage { path: sensor_root.join(rel) }
    }
    fn missing(&self, e: impl std::fmt::Display) -> NavsimError {
        NavsimError::Sensor { path: self.path.clone(), message: e.to_string() }
    }
    /// The raw file bytes.
    pub fn bytes(&self) -> Result<Vec<u8>> {
        std::fs::read(&self.path).map_err(|e| self.missing(e))
    }
    /// Width and height from the file header (no full decode).
    pub fn dimensions(&self) -> Result<(u32, u32)> {
        image::ImageReader::open(&self.path)
            .map_err(|e| self.missing(e))?
            .with_guessed_format()
            .map_err(|e| self.missing(e))?
            .into_dimensions()
            .map_err(|e| self.missing(e))
    }
    /// Decodes the image to RGB.
    pub fn load(&self) -> Result<RgbImage> {
        let bytes = self.bytes()?;
        let img = image::load_from_memory(&bytes).map_err(|e| self.missing(e))?.to_rgb8();
        Ok(RgbImage { width: img.width(), height: img.height(), pixels: img.into_raw() })
    }
}

/// A point cloud as navsim returns it: one row per field (`x y z intensity ring lidar_info`), float32.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    pub fields: Vec<String>,
    /// `rows[f][i]`: field `f` of point `i` (navsim's `(6, N)` array).
    pub rows: Vec<Vec<f32>>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.rows.first().map_or(0, Vec::len)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Reads a PCD v0.7 file (`DATA binary` or `ascii`; field sizes and types from the header: F 4/8, I/U 1/2/4/8,
/// COUNT 1), every value converted to float32 as navsim does.
pub fn read_pcd(path: &Path) -> Result<PointCloud> {
    let bad = |m: String| NavsimError::Sensor { path: path.to_path_buf(), message: m };
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    let mut fields = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<char> = Vec::new();
    let mut points = None;
    let mut pos = 0;
    let data_kind = loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .ok_or_else(|| bad("PCD header ends early".into()))?;
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = end + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("FIELDS") => fields = it.map(String::from).collect(),
            Some("SIZE") => {
                sizes = it.map(|s| s.parse().map_err(|_| bad(format!("bad SIZE {s}")))).collect::<Result<_>>()?
            }
            Some("TYPE") => types = it.map(|s| s.chars().next().unwrap_or('?')).collect(),
            Some("COUNT") if it.any(|c| c != "1") => {
                return Err(bad("PCD fields with COUNT > 1 are not supported".into()));
            }
            Some("POINTS") => points = it.next().and_then(|s| s.parse::<usize>().ok()),
            Some("DATA") => break it.next().unwrap_or("").to_string(),
            _ => {}
        }
    };
    let n = points.ok_or_else(|| bad("PCD header has no POINTS".into()))?;
    if sizes.len() != fields.len() || types.len() != fields.len() {
        return Err(bad("PCD FIELDS, SIZE and TYPE disagree".into()));
    }
    let mut rows = vec![Vec::with_capacity(n); fields.len()];
    match data_kind.as_str() {
        "binary" => {
            let stride: usize = sizes.iter().sum();
            let body =
                bytes.get(pos..pos + stride * n).ok_or_else(|| bad(format!("PCD data holds fewer than {n} points")))?;
            for p in body.chunks_exact(stride) {
                let mut off = 0;
                for (f, row) in rows.iter_mut().enumerate() {
                    let b = &p[off..off + sizes[f]];
                    off += sizes[f];
                    let mut w = [0u8; 8];
                    w[..b.len()].copy_from_slice(b);
                    let v = match (types[f], sizes[f]) {
                        ('F', 4) => f32::from_le_bytes([w[0], w[1], w[2], w[3]]),
                        ('F', 8) => f64::from_le_bytes(w) as f32,
                        ('U', 1 | 2 | 4 | 8) => u64::from_le_bytes(w) as f32,
                        ('I', s @ (1 | 2 | 4 | 8)) => {
                            let shift = 64 - 8 * s as u32;
                            ((u64::from_le_bytes(w) << shift) as i64 >> shift) as f32
                        }
                        (t, s) => return Err(bad(format!("unsupported PCD field type {t}{s}"))),
                    };
                    row.push(v);
                }
            }
        }
        "ascii" => {
            let text = String::from_utf8_lossy(&bytes[pos..]);
            for line in text.lines().filter(|l| !l.trim().is_empty()).take(n) {
                let vals: Vec<f32> = line
                    .split_whitespace()
                    .map(|s| s.parse().map_err(|_| bad(format!("bad PCD value {s}"))))
                    .collect::<Result<_>>()?;
                if vals.len() != fields.len() {
                    return Err(bad(format!("PCD line with {} values for {} fields", vals.len(), fields.len())));
                }
                for (row, v) in rows.iter_mut().zip(vals) {
                    row.push(v);
                }
            }
        }
        other => return Err(bad(format!("unsupported PCD DATA {other:?}"))),
    }
    if rows.first().is_some_and(|r| r.len() != n) {
        return Err(bad(format!("PCD data holds fewer than {n} points")));
    }
    Ok(PointCloud { fields, rows })
}
