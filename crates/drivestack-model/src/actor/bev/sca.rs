//! Spatial cross-attention (BEVFormer's `SpatialCrossAttention` + `MSDeformableAttention3D`): every BEV query owns
//! a pillar of height anchors; each anchor is projected into every camera through that camera's intrinsics and
//! extrinsics (`drivestack_scene::Camera::ego_to_pixel_matrix`, the one camera model of the project); the query
//! predicts sampling offsets (split evenly over the anchors) and attention weights per head and level; features
//! are bilinearly sampled at anchor + offset, weighted, and averaged over the cameras that see the pillar.

use burn::module::Module;
use burn::tensor::{activation, Device, Tensor, TensorData};
use drivestack_scene::Camera;

use super::super::init::Init;
use super::sampler::{bilinear_sample, grouped_maps};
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
        let ncam = proj.cameras;
        let na = proj.anchors;
        let per_anchor = np / na;
        let offsets = self.sampling_offsets.forward(query.clone()).reshape([b, 1, q, nh, nl, np, 2]);
        let weights = activation::softmax(self.attention_weights.forward(query).reshape([b, q, nh, nl * np]), 3)
            .reshape([b, 1, q, nh, nl, np]);
        // Visibility of each point's anchor, [1, cams, Q, 1, P].
        let vis: Vec<f32> = (0..ncam * q * np)
            .map(|k| {
                let (cq, p) = (k / np, k % np);
                if proj.visible[cq * na + p / per_anchor] {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let vis = Tensor::<5>::from_data(TensorData::new(vis, [1, ncam, q, 1, np]), &device);
        // The map each point reads does not depend on the level: one index tensor for all of them.
        let maps = grouped_maps(b * ncam, q, nh, np, &device);
        let mut total: Option<Tensor<5>> = None;
        for (l, feat) in feats.iter().enumerate() {
            let [bc, _, hl, wl] = feat.dims();
            // Values per (sample, camera, head): a table of [B*cams*heads*H*W, dh].
            let value = self.value_proj.forward(feat.clone().reshape([bc, c, hl * wl]).swap_dims(1, 2));
            let table = value.reshape([bc, hl * wl, nh, dh]).swap_dims(1, 2).reshape([bc * nh * hl * wl, dh]);
            let (x, y) = self.locations(&offsets, l, proj, [b, q, hl, wl], &device);
            let sampled = bilinear_sample(table, hl, wl, &maps, x, y).reshape([b, ncam, q, nh, np, dh]);
            let w = weights.clone().narrow(4, l, 1).reshape([b, 1, q, nh, np]) * vis.clone();
            let level = (sampled * w.unsqueeze_dim::<6>(5)).sum_dim(4).reshape([b, ncam, q, nh, dh]);
            total = Some(match total {
                Some(t) => t + level,
                None => level,
            });
        }
        let total = total.expect("at least one feature level");
        let counts: Vec<f32> = proj.hit_counts().iter().map(|&n| 1.0 / n.max(1) as f32).collect();
        let inv = Tensor::<3>::from_data(TensorData::new(counts, [1, q, 1]), &device);
        let out = total.sum_dim(1).reshape([b, q, c]) * inv;
        residual + self.output_proj.forward(out)
    }

    /// Pixel coordinates on level `l` of every sampling point (`[B, cams, Q, heads, P]` flattened; the map each
    /// reads is [`grouped_maps`]`(B * cams, Q, heads, P)`).
    fn locations(
        &self,
        offsets: &Tensor<7>,
        l: usize,
        proj: &PillarProjection,
        [b, q, hl, wl]: [usize; 4],
        device: &Device,
    ) -> (Tensor<1>, Tensor<1>) {
        let (nh, np) = (self.heads, self.points);
        let (ncam, na) = (proj.cameras, proj.anchors);
        let per_anchor = np / na;
        let mut rx = Vec::with_capacity(ncam * q * np);
        let mut ry = Vec::with_capacity(ncam * q * np);
        for cq in 0..ncam * q {
            for p in 0..np {
                let [u, v] = proj.uv[cq * na + p / per_anchor];
                rx.push(u * wl as f32);
                ry.push(v * hl as f32);
            }
        }
        let rx = Tensor::<5>::from_data(TensorData::new(rx, [1, ncam, q, 1, np]), device);
        let ry = Tensor::<5>::from_data(TensorData::new(ry, [1, ncam, q, 1, np]), device);
        let off = offsets.clone().narrow(4, l, 1).reshape([b, 1, q, nh, np, 2]);
        let ox = off.clone().narrow(5, 0, 1).reshape([b, 1, q, nh, np]);
        let oy = off.narrow(5, 1, 1).reshape([b, 1, q, nh, np]);
        let n = b * ncam * q * nh * np;
        let x = (rx + ox).reshape([n]);
        let y = (ry + oy).reshape([n]);
        (x, y)
    }
}
