//! Spatial cross-attention (BEVFormer's `SpatialCrossAttention` + `MSDeformableAttention3D`): every BEV query owns
//! a pillar of height anchors; each anchor is projected into every camera through that camera's intrinsics and
//! extrinsics (`drivestack_scene::Camera::ego_to_pixel_matrix`, the one camera model of the project); the query
//! predicts sampling offsets (split evenly over the anchors) and attention weights per head and level; features
//! are bilinearly sampled at anchor + offset, weighted, and averaged over the cameras that see the pillar.

use burn::module::Module;
use burn::tensor::{activation, IndexingUpdateOp, Int, Tensor, TensorData};
use drivestack_scene::Camera;

use super::super::init::Init;
use super::sampler::bilinear_sample;
use crate::layers::Dense;

/// Where the pillars land in the cameras: normalised image coordinates and visibility, host-side constants.
#[derive(Debug, Clone, PartialEq)]
pub struct PillarProjection {
    /// Cameras.
    pub cameras: usize,
    /// BEV queries.
    pub queries: usize,
    /// Height anchors per pillar.
    pub anchors: usize,
    /// `(u / W, v / H)` per `[camera][query][anchor]`, flattened.
    pub uv: Vec<[f32; 2]>,
    /// Whether the anchor is in front of the camera and inside its image, same layout.
    pub visible: Vec<bool>,
}

impl PillarProjection {
    /// Projects `points[query][anchor]` (ego frame, metres) into `cameras`, whose calibration is for the image size
    /// the backbone sees (use [`Camera::resized`] first).
    pub fn new(cameras: &[Camera], points: &[Vec<[f64; 3]>]) -> Self {
        let anchors = points.first().map_or(0, Vec::len);
        let mut uv = Vec::with_capacity(cameras.len() * points.len() * anchors);
        let mut visible = Vec::with_capacity(uv.capacity());
        for cam in cameras {
            let p = cam.ego_to_pixel_matrix();
            let (w, h) = (cam.width as f64, cam.height as f64);
            for pillar in points {
                for pt in pillar {
                    let hom: Vec<f64> = p.iter().map(|r| r[0] * pt[0] + r[1] * pt[1] + r[2] * pt[2] + r[3]).collect();
                    let d = hom[2];
                    // BEVFormer's eps on the depth: points behind (or at) the camera are not seen.
                    let (u, v) = if d > 1e-5 { (hom[0] / d / w, hom[1] / d / h) } else { (-1.0, -1.0) };
                    visible.push(d > 1e-5 && (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v));
                    uv.push([u as f32, v as f32]);
                }
            }
        }
        PillarProjection { cameras: cameras.len(), queries: points.len(), anchors, uv, visible }
    }

    /// The `(camera, query)` pairs where the camera sees at least one of the query's anchors, camera-major.
    pub fn visible_pairs(&self) -> Vec<(usize, usize)> {
        let (q, a) = (self.queries, self.anchors);
        (0..self.cameras)
            .flat_map(|c| (0..q).map(move |qi| (c, qi)))
            .filter(|&(c, qi)| (0..a).any(|ai| self.visible[(c * q + qi) * a + ai]))
            .collect()
    }

    /// Per query, how many cameras see at least one of its anchors.
    pub fn hit_counts(&self) -> Vec<usize> {
        let (q, a) = (self.queries, self.anchors);
        (0..q)
            .map(|qi| (0..self.cameras).filter(|&c| (0..a).any(|ai| self.visible[(c * q + qi) * a + ai])).count())
            .collect()
    }
}

/// The attention module.
#[derive(Module, Debug)]
pub struct SpatialCrossAttention {
    /// Sampling offsets `C -> heads * levels * points * 2` (level pixels).
    pub sampling_offsets: Dense,
    /// Attention weights `C -> heads * levels * points` (softmax over levels × points).
    pub attention_weights: Dense,
    /// Value projection `C -> C`.
    pub value_proj: Dense,
    /// Output projection `C -> C`.
    pub output_proj: Dense,
    /// Heads.
    pub heads: usize,
    /// Feature levels.
    pub levels: usize,
    /// Sampling points per query, head and level (a multiple of the anchors).
    pub points: usize,
}

impl SpatialCrossAttention {
    /// Fresh weights: offsets start small (the sampled area starts near the projected anchors).
    pub fn new(init: &mut Init, dim: usize, heads: usize, levels: usize, points: usize) -> Self {
        SpatialCrossAttention {
            sampling_offsets: init.dense_scaled(dim, heads * levels * points * 2, true, 0.1),
            attention_weights: init.dense_scaled(dim, heads * levels * points, true, 0.1),
            value_proj: init.dense(dim, dim, true),
            output_proj: init.dense(dim, dim, true),
            heads,
            levels,
            points,
        }
    }

    /// `query` `[B, Q, C]` (with the positional encoding added), `residual` `[B, Q, C]`, `feats[l]` the level-`l`
    /// maps `[B * cams, C, H_l, W_l]` (camera-major within a sample); returns `residual + output`.
    ///
    /// Only the (camera, query) pairs where the camera sees at least one of the query's anchors are sampled — the
    /// rebatching of BEVFormer's `SpatialCrossAttention` (`queries_rebatch`): every other pair's points would be
    /// masked to zero anyway. Each pair's sum over heads, levels and points is added into its query's row and the
    /// row divided by the number of cameras that see the pillar.
    pub fn forward(
        &self,
        query: Tensor<3>,
        residual: Tensor<3>,
        feats: &[Tensor<4>],
        proj: &PillarProjection,
    ) -> Tensor<3> {
        let device = query.device();
        let [b, q, c] = query.dims();
        let (nh, nl, np) = (self.heads, self.levels, self.points);
        let dh = c / nh;
        let (ncam, na) = (proj.cameras, proj.anchors);
        let per_anchor = np / na;
        let pairs = proj.visible_pairs();
        let m = pairs.len();
        if m == 0 {
            // No camera sees any pillar: the attention adds nothing (the projection of a zero sum).
            return residual + self.output_proj.forward(Tensor::zeros([b, q, c], &device));
        }
        let pair_query = Tensor::<1, Int>::from_data(
            TensorData::new(pairs.iter().map(|&(_, qi)| qi as i64).collect::<Vec<_>>(), [m]),
            &device,
        );
        let offsets =
            self.sampling_offsets.forward(query.clone()).select(1, pair_query.clone()).reshape([b, m, nh, nl, np, 2]);
        let weights = activation::softmax(self.attention_weights.forward(query).reshape([b, q, nh, nl * np]), 3)
            .select(1, pair_query.clone())
            .reshape([b, m, nh, nl, np]);
        // Per pair and point: the anchor's visibility and its projection (normalised image coordinates).
        let (mut vis, mut ru, mut rv) =
            (Vec::with_capacity(m * np), Vec::with_capacity(m * np), Vec::with_capacity(m * np));
        for &(cam, qi) in &pairs {
            for p in 0..np {
                let k = (cam * q + qi) * na + p / per_anchor;
                vis.push(if proj.visible[k] { 1.0f32 } else { 0.0 });
                ru.push(proj.uv[k][0]);
                rv.push(proj.uv[k][1]);
            }
        }
        let vis = Tensor::<4>::from_data(TensorData::new(vis, [1, m, 1, np]), &device);
        let ru = Tensor::<4>::from_data(TensorData::new(ru, [1, m, 1, np]), &device);
        let rv = Tensor::<4>::from_data(TensorData::new(rv, [1, m, 1, np]), &device);
        // Point (sample, pair, head, point) reads the value map of (sample, the pair's camera, head).
        let maps: Vec<i64> = (0..b)
            .flat_map(|bi| {
                pairs.iter().flat_map(move |&(cam, _)| {
                    (0..nh).flat_map(move |h| std::iter::repeat_n(((bi * ncam + cam) * nh + h) as i64, np))
                })
            })
            .collect();
        let n = maps.len();
        let maps = Tensor::<1, Int>::from_data(TensorData::new(maps, [n]), &device);
        let mut total: Option<Tensor<4>> = None;
        for (l, feat) in feats.iter().enumerate() {
            let [bc, _, hl, wl] = feat.dims();
            // Values per (sample, camera, head): a table of [B*cams*heads*H*W, dh].
            let value = self.value_proj.forward(feat.clone().reshape([bc, c, hl * wl]).swap_dims(1, 2));
            let table = value.reshape([bc, hl * wl, nh, dh]).swap_dims(1, 2).reshape([bc * nh * hl * wl, dh]);
            let off = offsets.clone().narrow(3, l, 1).reshape([b, m, nh, np, 2]);
            let ox = off.clone().narrow(4, 0, 1).reshape([b, m, nh, np]);
            let oy = off.narrow(4, 1, 1).reshape([b, m, nh, np]);
            let x = (ru.clone().mul_scalar(wl as f32) + ox).reshape([n]);
            let y = (rv.clone().mul_scalar(hl as f32) + oy).reshape([n]);
            let sampled = bilinear_sample(table, hl, wl, &maps, x, y).reshape([b, m, nh, np, dh]);
            let w = weights.clone().narrow(3, l, 1).reshape([b, m, nh, np]) * vis.clone();
            let level = (sampled * w.unsqueeze_dim::<5>(4)).sum_dim(3).reshape([b, m, nh, dh]);
            total = Some(match total {
                Some(t) => t + level,
                None => level,
            });
        }
        let per_pair = total.expect("at least one feature level").reshape([b, m, c]);
        let summed =
            Tensor::<3>::zeros([b, q, c], &device).select_assign(1, pair_query, per_pair, IndexingUpdateOp::Add);
        // The cameras that see each pillar: its number of pairs.
        let mut hits = vec![0usize; q];
        for &(_, qi) in &pairs {
            hits[qi] += 1;
        }
        let inv: Vec<f32> = hits.iter().map(|&k| 1.0 / k.max(1) as f32).collect();
        let inv = Tensor::<3>::from_data(TensorData::new(inv, [1, q, 1]), &device);
        residual + self.output_proj.forward(summed * inv)
    }
}
