//! Temporal self-attention (BEVFormer's `TemporalSelfAttention`, one level, two-BEV queue): each query looks at
//! its own cell in [previous BEV aligned to the current ego pose, current BEV queries], with learned offsets and
//! weights predicted from `[previous ‖ query]`, and the two queue results are averaged.

use burn::module::Module;
use burn::tensor::{activation, Tensor, TensorData};
use drivestack_scene::Pose2;

use super::super::init::Init;
use super::sampler::{bilinear_sample, grouped_maps};
use crate::layers::Dense;

/// Queue length (previous, current).
pub const QUEUE: usize = 2;

/// The BEV grid geometry shared by the encoder's parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevGrid {
    /// Rows (along ego x; row 0 is the farthest ahead).
    pub h: usize,
    /// Columns (along ego y; column 0 is the farthest left).
    pub w: usize,
    /// Half extent along x, metres (the grid covers `[-range_x, range_x]`).
    pub range_x: f64,
    /// Half extent along y, metres.
    pub range_y: f64,
}

impl BevGrid {
    /// Ego-frame `(x, y)` of the centre of cell `(row, col)`.
    pub fn cell_center(&self, row: usize, col: usize) -> (f64, f64) {
        let (cx, cy) = (2.0 * self.range_x / self.h as f64, 2.0 * self.range_y / self.w as f64);
        (self.range_x - (row as f64 + 0.5) * cx, self.range_y - (col as f64 + 0.5) * cy)
    }

    /// Continuous `(col, row)` pixel coordinates (cell centres at `+0.5`) of an ego-frame point.
    pub fn pixel_of(&self, x: f64, y: f64) -> (f64, f64) {
        let (cx, cy) = (2.0 * self.range_x / self.h as f64, 2.0 * self.range_y / self.w as f64);
        ((self.range_y - y) / cy, (self.range_x - x) / cx)
    }

    /// Cells.
    pub fn len(&self) -> usize {
        self.h * self.w
    }

    /// Whether the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Resamples a previous BEV `[B, H*W, C]` onto the current grid: `motion` is the current ego pose expressed in
/// the previous ego frame (`previous⁻¹ ∘ current`). Cells that fall outside the previous grid become zero.
pub fn align_previous(prev: Tensor<3>, grid: &BevGrid, motion: Pose2) -> Tensor<3> {
    let device = prev.device();
    let [b, n, c] = prev.dims();
    let (s, co) = motion.heading.sin_cos();
    let (mut xs, mut ys) = (Vec::with_capacity(b * n), Vec::with_capacity(b * n));
    for _ in 0..b {
        for r in 0..grid.h {
            for col in 0..grid.w {
                let (x, y) = grid.cell_center(r, col);
                let (px, py) = (motion.x + co * x - s * y, motion.y + s * x + co * y);
                let (u, v) = grid.pixel_of(px, py);
                xs.push(u as f32);
                ys.push(v as f32);
            }
        }
    }
    // Cell k of sample s reads map s.
    let maps = grouped_maps(b, n, 1, 1, &device);
    let x = Tensor::from_data(TensorData::new(xs, [b * n]), &device);
    let y = Tensor::from_data(TensorData::new(ys, [b * n]), &device);
    bilinear_sample(prev.reshape([b * n, c]), grid.h, grid.w, &maps, x, y).reshape([b, n, c])
}

/// The attention module.
#[derive(Module, Debug)]
pub struct TemporalSelfAttention {
    /// Offsets `2C -> queue * heads * points * 2` (BEV cells).
    pub sampling_offsets: Dense,
    /// Weights `2C -> queue * heads * points` (softmax over points).
    pub attention_weights: Dense,
    /// Value projection.
    pub value_proj: Dense,
    /// Output projection.
    pub output_proj: Dense,
    /// Heads.
    pub heads: usize,
    /// Points per head and queue entry.
    pub points: usize,
}

impl TemporalSelfAttention {
    /// Fresh weights.
    pub fn new(init: &mut Init, dim: usize, heads: usize, points: usize) -> Self {
        TemporalSelfAttention {
            sampling_offsets: init.dense_scaled(2 * dim, QUEUE * heads * points * 2, true, 0.1),
            attention_weights: init.dense_scaled(2 * dim, QUEUE * heads * points, true, 0.1),
            value_proj: init.dense(dim, dim, true),
            output_proj: init.dense(dim, dim, true),
            heads,
            points,
        }
    }

    /// `query` `[B, Q, C]` (the BEV queries), `pos` their positional encoding, `prev` the aligned previous BEV
    /// (`None` on the first frame: the queries stand in for it). Returns `query + output`.
    pub fn forward(&self, query: Tensor<3>, pos: Tensor<3>, prev: Option<Tensor<3>>, grid: &BevGrid) -> Tensor<3> {
        let device = query.device();
        let [b, q, c] = query.dims();
        let (nh, np) = (self.heads, self.points);
        let dh = c / nh;
        let prev = prev.unwrap_or_else(|| query.clone());
        let qp = query.clone() + pos;
        let both = Tensor::cat(vec![prev.clone(), qp], 2);
        let offsets = self.sampling_offsets.forward(both.clone()).reshape([b, q, QUEUE, nh, np, 2]);
        let weights = activation::softmax(self.attention_weights.forward(both).reshape([b, q, QUEUE, nh, np]), 4);
        // Values: queue-major [B, 2, Q, C] -> table [B*2*heads*Q, dh].
        let stacked = Tensor::stack::<4>(vec![prev, query.clone()], 1);
        let value = self.value_proj.forward(stacked);
        let table = value.reshape([b * QUEUE, q, nh, dh]).swap_dims(1, 2).reshape([b * QUEUE * nh * q, dh]);
        let (mut rx, mut ry) = (Vec::with_capacity(q), Vec::with_capacity(q));
        for r in 0..grid.h {
            for col in 0..grid.w {
                rx.push(col as f32 + 0.5);
                ry.push(r as f32 + 0.5);
            }
        }
        let rx = Tensor::<5>::from_data(TensorData::new(rx, [1, q, 1, 1, 1]), &device);
        let ry = Tensor::<5>::from_data(TensorData::new(ry, [1, q, 1, 1, 1]), &device);
        let n = b * q * QUEUE * nh * np;
        let x = (offsets.clone().narrow(5, 0, 1).reshape([b, q, QUEUE, nh, np]) + rx).reshape([n]);
        let y = (offsets.narrow(5, 1, 1).reshape([b, q, QUEUE, nh, np]) + ry).reshape([n]);
        // Point (s, q, t, h, p) reads map (s * QUEUE + t) * heads + h of the queue-major table.
        let maps = grouped_maps(b, q, QUEUE * nh, np, &device);
        let sampled = bilinear_sample(table, grid.h, grid.w, &maps, x, y).reshape([b, q, QUEUE, nh, np, dh]);
        let out =
            (sampled * weights.unsqueeze_dim::<6>(5)).sum_dim(4).sum_dim(2).reshape([b, q, c]).div_scalar(QUEUE as f64);
        query + self.output_proj.forward(out)
    }
}
