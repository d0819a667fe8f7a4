//! Bilinear sampling of feature maps at continuous, learned locations, with gradients to both the features and
//! the locations (burn's `grid_sample` has no autodiff on every backend, so it is written here from `select`
//! and element-wise ops, which all have derivatives).
//!
//! Convention: PyTorch's `grid_sample(align_corners=False, padding_mode="zeros")` in pixel units: the centre of
//! pixel `(i, j)` (column, row) is at `(i + 0.5, j + 0.5)`, and taps outside the map contribute zero.

use burn::tensor::{Device, Int, Tensor, TensorData};

/// Samples `table` `[M * H * W, C]` (M maps of `H × W` cells, row-major, one row per cell) at `P` points: point `k`
/// reads map `maps[k]` at pixel coordinates `(x[k], y[k])`. Returns `[P, C]`.
///
/// Differentiable in `table`, `x` and `y` (the tap indices are constants of the floor, the weights are not).
pub fn bilinear_sample(
    table: Tensor<2>,
    h: usize,
    w: usize,
    maps: &Tensor<1, Int>,
    x: Tensor<1>,
    y: Tensor<1>,
) -> Tensor<2> {
    let xc = x.sub_scalar(0.5);
    let yc = y.sub_scalar(0.5);
    let x0 = xc.clone().detach().floor();
    let y0 = yc.clone().detach().floor();
    let fx = xc - x0.clone();
    let fy = yc - y0.clone();
    let base = maps.clone().mul_scalar((h * w) as i64);
    let taps = [
        (0.0, 0.0, fx.clone().neg().add_scalar(1.0) * fy.clone().neg().add_scalar(1.0)),
        (1.0, 0.0, fx.clone() * fy.clone().neg().add_scalar(1.0)),
        (0.0, 1.0, fx.clone().neg().add_scalar(1.0) * fy.clone()),
        (1.0, 1.0, fx * fy),
    ];
    let mut out: Option<Tensor<2>> = None;
    for (dx, dy, weight) in taps {
        let xi = x0.clone().add_scalar(dx);
        let yi = y0.clone().add_scalar(dy);
        let inside = xi.clone().greater_equal_elem(0.0).float()
            * xi.clone().lower_equal_elem((w - 1) as f64).float()
            * yi.clone().greater_equal_elem(0.0).float()
            * yi.clone().lower_equal_elem((h - 1) as f64).float();
        let idx = base.clone()
            + yi.clamp(0.0, (h - 1) as f64).int().mul_scalar(w as i64)
            + xi.clamp(0.0, (w - 1) as f64).int();
        let rows = table.clone().select(0, idx);
        let term = rows * (weight * inside).unsqueeze_dim::<2>(1);
        out = Some(match out {
            Some(o) => o + term,
            None => term,
        });
    }
    out.expect("four taps were summed")
}

/// An `[P]` int tensor of map indices from host values.
pub fn map_indices(maps: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = maps.iter().map(|&m| m as i64).collect();
    let n = data.len();
    Tensor::from_data(TensorData::new(data, [n]), device)
}

/// The map index of every sampling point laid out `[outer, queries, inner, points]` (flattened row-major), where
/// point `(o, q, i, p)` reads map `o * inner + i`: the pattern of both attentions, whose value tables stack one
/// map per (sample, camera or queue entry) × head. Built on `device` (arange, reshape, expand), no host copy.
///
/// Spatial cross-attention: `outer = B * cams`, `inner = heads`; temporal self-attention: `outer = B`,
/// `inner = queue * heads`; the previous-BEV alignment: `outer = B`, `inner = points = 1`.
pub fn grouped_maps(outer: usize, queries: usize, inner: usize, points: usize, device: &Device) -> Tensor<1, Int> {
    let n = outer * queries * inner * points;
    Tensor::<1, Int>::arange(0..(outer * inner) as i64, device)
        .reshape([outer, 1, inner, 1])
        .expand([outer, queries, inner, points])
        .reshape([n])
}
