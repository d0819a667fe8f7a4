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
use drivestack_model::burn::tensor::Tensor;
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

/// `L_bev`: the mean binary cross-entropy of `logits` `[N, H*W, P]` against `targets` (per item, `H*W·P` bytes in
/// [`cell_major`] layout), `softplus(x) − x·y` in its stable form `max(x, 0) − x·y + ln(1 + e^{−|x|})`. Every
/// pixel of every plane weighs the same.
pub fn bev_bce(logits: Tensor<3>, targets: &[&[u8]]) -> Result<Tensor<1>> {
    let [n, cells, p] = logits.dims();
    if targets.len() != n || targets.iter().any(|t| t.len() != cells * p) {
        let lens: Vec<usize> = targets.iter().map(|t| t.len()).collect();
        return Err(TrainError::Input(format!(
            "L_bev: {n} BEV maps of {cells}×{p} outputs against targets of lengths {lens:?}"
        )));
    }
    let device = logits.device();
    let y: Vec<f32> = targets.iter().flat_map(|t| t.iter().map(|&v| f32::from(v))).collect();
    let y = Tensor::<3>::from_data(drivestack_model::burn::tensor::TensorData::new(y, [n, cells, p]), &device);
    let x = logits;
    let loss = x.clone().clamp_min(0.0) - x.clone() * y + x.abs().neg().exp().add_scalar(1.0).log();
    Ok(loss.mean().reshape([1]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivestack_model::burn::tensor::TensorData;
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
    fn the_binary_cross_entropy_is_the_hand_computed_mean() {
        let device = cpu_device();
        let x = [2.0f32, -1.0, 0.0, 30.0];
        let y = [1u8, 1, 0, 0];
        let logits = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, 2, 2]), &device);
        let got = bev_bce(logits, &[&y]).unwrap().into_scalar::<f32>();
        let bce =
            |x: f32, y: f32| -(y * (1.0 / (1.0 + (-x).exp())).ln() + (1.0 - y) * (1.0 - 1.0 / (1.0 + (-x).exp())).ln());
        // ln(1 + e^2)-2, ln(1 + e), ln 2, and 30 (the stable form; the naive one gives ∞ at x = 30).
        let want = (bce(2.0, 1.0) + bce(-1.0, 1.0) + bce(0.0, 0.0) + 30.0) / 4.0;
        assert!((got - want).abs() < 1e-5, "{got} against {want}");
        let bad = Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, 2, 2]), &device);
        assert!(bev_bce(bad, &[&y[..3]]).is_err());
    }
}
