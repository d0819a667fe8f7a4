//! `P_bev`: the BEV map to decoder-width tokens, shaped as Qwen3-VL's PatchMerger (2×2 merge, LayerNorm, MLP).
//! One projection gives the input BEV tokens `Z_bev` (norm before the merge, as the main merger), one per
//! DeepStack layer gives the layer-specific `Z_bev_ℓ` (norm after the merge, as the DeepStack mergers).

use burn::tensor::Tensor;

use super::init::Init;
use crate::vision::Merger;

/// A fresh PatchMerger-shaped projection `C -> D` over 2×2 cells.
pub fn new_bev_merger(init: &mut Init, bev_dim: usize, out: usize, postshuffle: bool) -> Merger {
    let wide = 4 * bev_dim;
    Merger {
        norm: init.layer_norm(if postshuffle { wide } else { bev_dim }, 1e-6),
        fc1: init.dense(wide, wide, true),
        fc2: init.dense(wide, out, true),
        postshuffle,
        unit: 4,
    }
}

/// Reorders a BEV map `[B, H*W, C]` (row-major cells) into merge-block order `[B*H*W, C]`: for each 2×2 block (row
/// of blocks, then column), its four cells top-left, top-right, bottom-left, bottom-right — the order the vision
/// patches have, so the merger sees the same layout and MRoPE's `(h, w)` of token `k` is block `k`'s.
pub fn merge_order(bev: Tensor<3>, h: usize, w: usize) -> Tensor<2> {
    let [b, _, c] = bev.dims();
    bev.reshape([b, h / 2, 2, w / 2, 2, c]).permute([0, 1, 3, 2, 4, 5]).reshape([b * h * w, c])
}

/// Projects a BEV map `[B, H*W, C]` with `merger` to tokens `[B, H*W/4, D]`.
pub fn project(merger: &Merger, bev: Tensor<3>, h: usize, w: usize) -> Tensor<3> {
    let b = bev.dims()[0];
    let (tokens, _) = merger.forward(merge_order(bev, h, w));
    let d = tokens.dims()[1];
    tokens.reshape([b, h * w / 4, d])
}
