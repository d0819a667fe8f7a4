//! The target of `L_bev`, the BEV semantic auxiliary loss ([`crate::config::LossConfig::lambda_bev`]): the
//! current frame's semantic raster ([`BevRaster`]: drivable area, lane centre lines, boundaries, crosswalks,
//! vehicles, pedestrians, red-light connectors) over the BEV grid's extent, `sub × sub` pixels per BEV cell, laid
//! out cell by cell in the order the BEV map holds its cells, so that the head's outputs for cell `k` are
//! compared with the pixels cell `k` covers.
//!
//! The raster and the BEV grid share their conventions (row 0 the forward edge at `x = +range`, column 0 the
//! left edge at `y = +range`, centred on the current rear axle), so BEV cell `(row, col)` covers raster rows
//! `row·sub ..` and columns `col·sub ..`. The target reads the current frame only (map and agents as they are
//! now), never the future.

use drivestack_model::actor::bev::BevConfig;
use drivestack_model::burn::tensor::{Tensor, TensorData};
use drivestack_raster::bev_raster::{BevRaster, BevRasterConfig, BEV_CHANNELS};
use drivestack_scene::{Map, Scene};

use crate::error::{Result, TrainError};

/// The semantic planes `L_bev` predicts.
pub const BEV_TARGET_CHANNELS: usize = BEV_CHANNELS.len();

/// The raster geometry of a `sub`-pixels-per-cell target over `bev`'s grid.
pub fn raster_config(bev: &BevConfig, sub: usize) -> BevRasterConfig {
    BevRasterConfig { half_range_m: bev.range_m, metres_per_pixel: 2.0 * bev.range_m / (bev.bev_h * sub) as f64 }
}

/// Reorders `raster`'s planes (each `(h·sub) × (w·sub)`) into the target layout: for each BEV cell (row-major),
/// for each channel, its `sub × sub` pixels row-major. Bytes 0 / 1.
pub fn cell_major(raster: &BevRaster, h: usize, w: usize, sub: usize) -> Result<Vec<u8>> {
    let planes = raster.channels();
    let (pw, ph) = (w * sub, h * sub);
    if let Some(p) = planes.iter().find(|p| (p.width as usize, p.height as usize) != (pw, ph)) {
        return Err(TrainError::Input(format!(
            "BEV raster of {}×{} pixels for a {h}×{w} grid at {sub} pixels per cell (expected {pw}×{ph})",
            p.width, p.height
        )));
    }
    let mut out = Vec::with_capacity(h * w * planes.len() * sub * sub);
    for row in 0..h {
        for col in 0..w {
            for p in &planes {
                for dy in 0..sub {
                    let start = (row * sub + dy) * pw + col * sub;
                    out.extend_from_slice(&p.data[start..start + sub]);
                }
            }
        }
    }
    Ok(out)
}

/// The `L_bev` target of `scene`'s current frame for a BEV grid `bev` at `sub` pixels per cell.
pub fn bev_target(scene: &Scene, map: &Map, bev: &BevConfig, sub: usize) -> Result<Vec<u8>> {
    if bev.bev_h != bev.bev_w {
        return Err(TrainError::Input(format!(
            "L_bev needs a square BEV grid (the raster is square), found {}×{}",
            bev.bev_h, bev.bev_w
        )));
    }
    let raster = BevRaster::render(scene, map, &raster_config(bev, sub));
    cell_major(&raster, bev.bev_h, bev.bev_w, sub)
}

/// `L_bev`: the binary cross-entropy of `logits` `[N, H*W, P]` against `targets` (per item, `H*W·P` bytes in
/// [`cell_major`] layout, `P = channels · sub²`), `softplus(x) − x·y` in its stable form
/// `max(x, 0) − x·y + ln(1 + e^{−|x|})`, class-balanced per channel: each channel's set and unset pixels of the
/// batch weigh half each (a channel with no set pixel: its unset pixels all of it), and the channels equally.
/// Vehicles, walkers and red lights cover 0–3 % of the grid: under the plain mean a head that never predicts them
/// loses almost nothing (measured: IoU 0.000 for vehicles and pedestrians after 1,624 `small` steps).
pub fn bev_bce(logits: Tensor<3>, targets: &[&[u8]], channels: usize) -> Result<Tensor<1>> {
    let [n, cells, p] = logits.dims();
    if targets.len() != n || targets.iter().any(|t| t.len() != cells * p) || channels == 0 || p % channels != 0 {
        let lens: Vec<usize> = targets.iter().map(|t| t.len()).collect();
        return Err(TrainError::Input(format!(
            "L_bev: {n} BEV maps of {cells}×{p} outputs ({channels} channels) against targets of lengths {lens:?}"
        )));
    }
    let per_channel = p / channels;
    let channel = |j: usize| (j % p) / per_channel;
    let mut set = vec![0usize; channels];
    let mut unset = vec![0usize; channels];
    for t in targets {
        for (j, &v) in t.iter().enumerate() {
            if v != 0 {
                set[channel(j)] += 1;
            } else {
                unset[channel(j)] += 1;
            }
        }
    }
    let weight = |c: usize, on: bool| -> f32 {
        let share = if set[c] == 0 || unset[c] == 0 { 1.0 } else { 0.5 };
        let count = if on { set[c] } else { unset[c] };
        (share / (count.max(1) * channels) as f64) as f32
    };
    let (mut y, mut w) = (Vec::with_capacity(n * cells * p), Vec::with_capacity(n * cells * p));
    for t in targets {
        for (j, &v) in t.iter().enumerate() {
            y.push(f32::from(v.min(1)));
            w.push(weight(channel(j), v != 0));
        }
    }
    let device = logits.device();
    let host = |d: Vec<f32>| Tensor::<3>::from_data(TensorData::new(d, [n, cells, p]), &device);
    let (y, w) = (host(y), host(w));
    let x = logits;
    let loss = x.clone().clamp_min(0.0) - x.clone() * y + x.abs().neg().exp().add_scalar(1.0).log();
    Ok((loss * w).sum().reshape([1]))
}

/// Per-channel intersection and union of the head's predictions (logit > 0) with the targets, summed over
/// scenes: how much of the map and the agents the BEV encoder recovers from the cameras.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IouCounts {
    /// Pixels predicted and set, per channel.
    pub intersection: [u64; BEV_TARGET_CHANNELS],
    /// Pixels predicted or set, per channel.
    pub union: [u64; BEV_TARGET_CHANNELS],
}

impl IouCounts {
    /// Adds one scene: `logits` and `target` in [`cell_major`] layout at `sub` pixels per cell.
    pub fn add(&mut self, logits: &[f32], target: &[u8], sub: usize) -> Result<()> {
        let per_cell = BEV_TARGET_CHANNELS * sub * sub;
        if logits.len() != target.len() || sub == 0 || !logits.len().is_multiple_of(per_cell) {
            return Err(TrainError::Input(format!(
                "BEV IoU: {} logits against {} target pixels at {sub} pixels per cell",
                logits.len(),
                target.len()
            )));
        }
        for (j, (&x, &y)) in logits.iter().zip(target).enumerate() {
            let c = (j % per_cell) / (sub * sub);
            let (p, t) = (x > 0.0, y != 0);
            self.intersection[c] += u64::from(p && t);
            self.union[c] += u64::from(p || t);
        }
        Ok(())
    }

    /// IoU per channel in [`BEV_CHANNELS`] order (`None` where neither prediction nor target has a pixel).
    pub fn iou(&self) -> Vec<(&'static str, Option<f64>)> {
        BEV_CHANNELS
            .iter()
            .enumerate()
            .map(|(c, &name)| (name, (self.union[c] > 0).then(|| self.intersection[c] as f64 / self.union[c] as f64)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_model::cpu_device;
    use drivestack_raster::bev_raster::Plane;

    fn plane(w: u32, h: u32, set: &[(u32, u32)]) -> Plane {
        let mut data = vec![0u8; (w * h) as usize];
        for &(x, y) in set {
            data[(y * w + x) as usize] = 1;
        }
        Plane { width: w, height: h, data }
    }

    #[test]
    fn each_cell_holds_its_own_pixels_channel_by_channel() {
        // A 2×2 grid at 2 pixels per cell: 4×4 planes. Pixel (column 3, row 0) is cell (0, 1)'s top-right;
        // pixel (column 0, row 3) is cell (1, 0)'s bottom-left.
        let empty = plane(4, 4, &[]);
        let raster = BevRaster {
            config: BevRasterConfig { half_range_m: 4.0, metres_per_pixel: 2.0 },
            drivable_area: plane(4, 4, &[(3, 0)]),
            lanes: empty.clone(),
            boundaries: empty.clone(),
            crosswalks: empty.clone(),
            vehicles: plane(4, 4, &[(0, 3)]),
            pedestrians: empty.clone(),
            red_lights: empty,
        };
        let t = cell_major(&raster, 2, 2, 2).unwrap();
        let per_cell = 7 * 4;
        assert_eq!(t.len(), 4 * per_cell);
        let set: Vec<usize> = t.iter().enumerate().filter(|(_, &v)| v == 1).map(|(i, _)| i).collect();
        // Cell 1 (row 0, col 1), channel 0, sub-pixel (0, 1) → 1·28 + 0·4 + 1; cell 2 (row 1, col 0),
        // channel 4 (vehicles), sub-pixel (1, 0) → 2·28 + 4·4 + 2.
        assert_eq!(set, vec![per_cell + 1, 2 * per_cell + 16 + 2]);
        assert!(cell_major(&raster, 2, 2, 3).is_err(), "a grid the planes do not fit is refused");
    }

    #[test]
    fn a_vehicle_ahead_lands_in_the_cell_the_bev_grid_puts_ahead() {
        // The scorer's synthetic scene puts agents around the ego; each vehicle's pixels must fall in the BEV
        // cells whose centres (the encoder's own geometry) are nearest to it.
        let (scene, map) = drivestack_raster::synthetic::dense_scene();
        let bev = drivestack_model::actor::presets::preset("small").unwrap().config.bev;
        let sub = 4;
        let t = bev_target(&scene, &map, &bev, sub).unwrap();
        let grid = bev.grid();
        let per_cell = BEV_TARGET_CHANNELS * sub * sub;
        let frame = &scene.frames[scene.current_index()];
        let ego = frame.ego.pose;
        let mut checked = 0;
        for a in frame.agents.iter().filter(|a| a.kind == drivestack_scene::AgentKind::Vehicle) {
            let p = ego.inverse_transform_point(a.pose.position());
            if p.x.abs() > 28.0 || p.y.abs() > 28.0 {
                continue;
            }
            let (col, row) = grid.pixel_of(p.x, p.y);
            let cell = row as usize * bev.bev_w + col as usize;
            let vehicles = &t[cell * per_cell + 4 * sub * sub..cell * per_cell + 5 * sub * sub];
            assert!(vehicles.contains(&1), "vehicle at ego ({:.1}, {:.1}) not in its cell {cell}", p.x, p.y);
            checked += 1;
        }
        assert!(checked > 0, "the synthetic scene has a vehicle within the grid");
    }

    #[test]
    fn iou_counts_each_channel_on_its_own() {
        // One cell at 1 pixel per cell: 7 outputs, one per channel.
        let mut n = IouCounts::default();
        n.add(&[1.0, 1.0, -1.0, -1.0, 2.0, -3.0, 0.0], &[1, 0, 1, 0, 1, 0, 0], 1).unwrap();
        n.add(&[1.0, -1.0, -1.0, -1.0, 2.0, -3.0, 0.0], &[1, 0, 0, 0, 0, 0, 0], 1).unwrap();
        let iou: Vec<Option<f64>> = n.iou().into_iter().map(|(_, v)| v).collect();
        assert_eq!(iou, vec![Some(1.0), Some(0.0), Some(0.0), None, Some(0.5), None, None]);
        assert!(n.add(&[0.0; 7], &[0; 6], 1).is_err());
    }

    #[test]
    fn the_binary_cross_entropy_is_balanced_per_channel() {
        let device = cpu_device();
        let bce = |x: f64, y: f64| {
            let p = 1.0 / (1.0 + (-x).exp());
            -(y * p.ln() + (1.0 - y) * (1.0 - p).ln())
        };
        // Two channels, two pixels each, one cell: channel 0 has one set and one unset pixel, channel 1 none set.
        let x = [2.0f32, -1.0, 0.5, 30.0];
        let y = [1u8, 0, 0, 0];
        let logits = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, 1, 4]), &device);
        let got = bev_bce(logits, &[&y], 2).unwrap().into_scalar::<f32>() as f64;
        // Channel 0: half on its set pixel, half on its unset one; channel 1: the mean of its two unset pixels
        // (30 through the stable form: the naive one gives ∞); the channels equally.
        let c0 = 0.5 * bce(2.0, 1.0) + 0.5 * bce(-1.0, 0.0);
        let c1 = 0.5 * (bce(0.5, 0.0) + 30.0);
        let want = 0.5 * (c0 + c1);
        assert!((got - want).abs() < 1e-5, "{got} against {want}");
        let bad = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, 1, 4]), &device);
        assert!(bev_bce(bad.clone(), &[&y[..3]], 2).is_err());
        assert!(bev_bce(bad, &[&y], 3).is_err(), "4 outputs do not split into 3 channels");
    }
}
