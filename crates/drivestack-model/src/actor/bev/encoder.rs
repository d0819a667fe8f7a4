//! The BEV encoder: backbone + FPN on every camera, learned BEV queries with a learned (row ‖ column) positional
//! encoding, and one BEVFormer layer in BEVFormer's order `self_attn → norm → cross_attn → norm → ffn → norm`
//! (temporal self-attention, spatial cross-attention, FFN). Output: the BEV feature map `[B, H*W, C]`.

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Int, Tensor, TensorData};
use drivestack_scene::{Camera, Pose2};
use serde::{Deserialize, Serialize};

use super::super::init::Init;
use super::backbone::{Backbone, BackboneConfig};
use super::sca::{PillarProjection, SpatialCrossAttention};
use super::tsa::{align_previous, BevGrid, TemporalSelfAttention};
use crate::error::{ModelError, Result};
use crate::layers::{Dense, LayerNorm};

/// BEV encoder hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BevConfig {
    /// Backbone and neck (its `fpn_width` is the BEV width `C`).
    pub backbone: BackboneConfig,
    /// Grid rows (along ego x).
    pub bev_h: usize,
    /// Grid columns (along ego y).
    pub bev_w: usize,
    /// Half extent of the grid, metres (BEVFormer's `pc_range`: ±32 m for NAVSIM).
    pub range_m: f64,
    /// Pillar bottom and top, metres in the ego frame (`[-2, 6]` as RAP's encoder).
    pub z_range: [f64; 2],
    /// Height anchors per pillar (4).
    pub anchors: usize,
    /// Attention heads (both attentions).
    pub heads: usize,
    /// Spatial cross-attention points per head and level (8 = 2 per anchor).
    pub sca_points: usize,
    /// Temporal self-attention points per head and queue entry (4).
    pub tsa_points: usize,
    /// FFN inner width.
    pub ffn_dim: usize,
    /// Camera image size the backbone sees, `(width, height)`.
    pub image_size: (u32, u32),
    /// Number of cameras.
    pub cameras: usize,
}

impl BevConfig {
    /// The BEV width `C`.
    pub fn dim(&self) -> usize {
        self.backbone.fpn_width
    }

    /// The grid geometry.
    pub fn grid(&self) -> BevGrid {
        BevGrid { h: self.bev_h, w: self.bev_w, range_x: self.range_m, range_y: self.range_m }
    }

    /// Heights of the anchors: BEVFormer's `linspace(0.5, Z - 0.5, anchors) / Z` of the pillar.
    pub fn anchor_heights(&self) -> Vec<f64> {
        let [z0, z1] = self.z_range;
        let span = z1 - z0;
        let n = self.anchors;
        (0..n)
            .map(|i| {
                let t = if n == 1 { 0.5 } else { 0.5 + i as f64 * (span - 1.0) / (n - 1) as f64 };
                z0 + t
            })
            .collect()
    }

    /// Ego-frame pillar points `[query][anchor]`, queries row-major over the grid.
    pub fn pillar_points(&self) -> Vec<Vec<[f64; 3]>> {
        let grid = self.grid();
        let zs = self.anchor_heights();
        let mut out = Vec::with_capacity(grid.len());
        for r in 0..grid.h {
            for c in 0..grid.w {
                let (x, y) = grid.cell_center(r, c);
                out.push(zs.iter().map(|&z| [x, y, z]).collect());
            }
        }
        out
    }

    /// Checks the divisibilities the layers rely on.
    pub fn validate(&self) -> Result<()> {
        let invalid = |field: &str, message: String| ModelError::invalid_config(format!("bev.{field}"), message);
        let c = self.dim();
        if self.heads == 0 || !c.is_multiple_of(self.heads) {
            return Err(invalid("heads", format!("BEV width {c} is not divisible by {} heads", self.heads)));
        }
        if self.anchors == 0 || !self.sca_points.is_multiple_of(self.anchors) {
            let message = format!("{} SCA points do not split over {} anchors", self.sca_points, self.anchors);
            return Err(invalid("sca_points", message));
        }
        if !c.is_multiple_of(2) || !self.bev_h.is_multiple_of(2) || !self.bev_w.is_multiple_of(2) {
            let field = match (c.is_multiple_of(2), self.bev_h.is_multiple_of(2)) {
                (false, _) => "backbone.fpn_width",
                (true, false) => "bev_h",
                (true, true) => "bev_w",
            };
            return Err(invalid(
                field,
                "the BEV width and grid sides must be even (positional halves, 2×2 merge)".into(),
            ));
        }
        if self.backbone.out_stages.is_empty()
            || self.backbone.out_stages.iter().any(|&s| s >= self.backbone.blocks.len())
        {
            return Err(invalid("backbone.out_stages", "the FPN needs at least one existing backbone stage".into()));
        }
        Ok(())
    }

    /// Parameter count (backbone, neck, queries, positions, the layer).
    pub fn num_params(&self) -> usize {
        let c = self.dim();
        let (nh, nl) = (self.heads, self.backbone.out_stages.len());
        let lin = |i: usize, o: usize| i * o + o;
        let tsa = lin(2 * c, 2 * nh * self.tsa_points * 3) + 2 * lin(c, c);
        let sca = lin(c, nh * nl * self.sca_points * 3) + 2 * lin(c, c);
        self.backbone.num_params()
            + self.bev_h * self.bev_w * c
            + (self.bev_h + self.bev_w) * c / 2
            + self.cameras * c
            + nl * c
            + tsa
            + sca
            + lin(c, self.ffn_dim)
            + lin(self.ffn_dim, c)
            + 3 * 2 * c
    }
}

/// A previous frame's BEV and how the ego moved since.
#[derive(Debug, Clone)]
pub struct PreviousBev {
    /// The previous BEV `[B, H*W, C]`.
    pub bev: Tensor<3>,
    /// The current ego pose in the previous ego frame (`previous⁻¹ ∘ current`).
    pub motion: Pose2,
}

/// The encoder.
#[derive(Module, Debug)]
pub struct BevEncoder {
    /// Image backbone and FPN.
    pub backbone: Backbone,
    /// Learned BEV queries `[H*W, C]`.
    pub queries: Param<Tensor<2>>,
    /// Row half of the positional encoding `[H, C/2]`.
    pub row_embed: Param<Tensor<2>>,
    /// Column half of the positional encoding `[W, C/2]`.
    pub col_embed: Param<Tensor<2>>,
    /// Per-camera feature embedding `[cams, C]`.
    pub cams_embeds: Param<Tensor<2>>,
    /// Per-level feature embedding `[levels, C]`.
    pub level_embeds: Param<Tensor<2>>,
    /// Temporal self-attention.
    pub tsa: TemporalSelfAttention,
    /// Norm after the temporal self-attention.
    pub norm1: LayerNorm,
    /// Spatial cross-attention.
    pub sca: SpatialCrossAttention,
    /// Norm after the cross-attention.
    pub norm2: LayerNorm,
    /// FFN in.
    pub ffn1: Dense,
    /// FFN out.
    pub ffn2: Dense,
    /// Norm after the FFN.
    pub norm3: LayerNorm,
    /// The configuration.
    #[module(skip)]
    pub config: BevConfig,
    /// [`BevConfig::pillar_points`], fixed by the configuration: computed once at construction, projected into
    /// the given cameras every forward.
    #[module(skip)]
    pub pillar_points: Vec<Vec<[f64; 3]>>,
}

impl BevEncoder {
    /// Fresh weights from `init`.
    pub fn new(c: &BevConfig, init: &mut Init) -> Result<Self> {
        c.validate()?;
        let d = c.dim();
        let levels = c.backbone.out_stages.len();
        Ok(BevEncoder {
            backbone: Backbone::new(&c.backbone, init),
            queries: init.param([c.bev_h * c.bev_w, d], 1.0),
            row_embed: init.param([c.bev_h, d / 2], 1.0),
            col_embed: init.param([c.bev_w, d / 2], 1.0),
            cams_embeds: init.param([c.cameras, d], 0.1),
            level_embeds: init.param([levels, d], 0.1),
            tsa: TemporalSelfAttention::new(init, d, c.heads, c.tsa_points),
            norm1: init.layer_norm(d, 1e-5),
            sca: SpatialCrossAttention::new(init, d, c.heads, levels, c.sca_points),
            norm2: init.layer_norm(d, 1e-5),
            ffn1: init.dense(d, c.ffn_dim, true),
            ffn2: init.dense_scaled(c.ffn_dim, d, true, 0.5),
            norm3: init.layer_norm(d, 1e-5),
            config: c.clone(),
            pillar_points: c.pillar_points(),
        })
    }

    /// The learned positional encoding `[H*W, C]`: `[col_embed[c] ‖ row_embed[r]]` for cell `(r, c)`.
    pub fn positional_encoding(&self) -> Tensor<2> {
        let (h, w) = (self.config.bev_h, self.config.bev_w);
        let d = self.config.dim();
        let device = self.queries.val().device();
        let rows: Vec<i64> = (0..h * w).map(|k| (k / w) as i64).collect();
        let cols: Vec<i64> = (0..h * w).map(|k| (k % w) as i64).collect();
        let ri = Tensor::<1, Int>::from_data(TensorData::new(rows, [h * w]), &device);
        let ci = Tensor::<1, Int>::from_data(TensorData::new(cols, [h * w]), &device);
        let pos = Tensor::cat(vec![self.col_embed.val().select(0, ci), self.row_embed.val().select(0, ri)], 1);
        debug_assert_eq!(pos.dims(), [h * w, d]);
        pos
    }

    /// Image features: `images` `[B * cams, 3, H, W]` (camera-major within a sample, normalised) to one map per
    /// FPN level with the camera and level embeddings added.
    pub fn image_features(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        let [bc, _, _, _] = images.dims();
        let cams = self.config.cameras;
        let d = self.config.dim();
        let feats = self.backbone.forward(images);
        feats
            .into_iter()
            .enumerate()
            .map(|(l, f)| {
                let level = self.level_embeds.val().narrow(0, l, 1).reshape([1, d, 1, 1]);
                let cam = self.cams_embeds.val().reshape([1, cams, d, 1, 1]).expand([bc / cams, cams, d, 1, 1]);
                f + level + cam.reshape([bc, d, 1, 1])
            })
            .collect()
    }

    /// Encodes `images` `[B * cams, 3, H, W]` of `cameras` (calibrated for `config.image_size`) into the BEV
    /// `[B, H*W, C]`; `previous` feeds the temporal self-attention (the first frame duplicates the queries).
    pub fn forward(&self, images: Tensor<4>, cameras: &[Camera], previous: Option<&PreviousBev>) -> Result<Tensor<3>> {
        let c = &self.config;
        let [bc, ch, ih, iw] = images.dims();
        if cameras.len() != c.cameras || ch != 3 || bc % c.cameras != 0 || bc == 0 {
            return Err(ModelError::Input(format!(
                "BEV encoder expects [B*{}, 3, H, W] images of {} cameras, got {:?} and {} cameras",
                c.cameras,
                c.cameras,
                [bc, ch, ih, iw],
                cameras.len()
            )));
        }
        if cameras.iter().any(|cam| (cam.width, cam.height) != (iw as u32, ih as u32)) {
            return Err(ModelError::Input(format!("camera calibrations must be for {iw}x{ih} images")));
        }
        let b = bc / c.cameras;
        let device: Device = images.device();
        let grid = c.grid();
        let d = c.dim();
        let q = grid.len();
        let queries = self.queries.val().unsqueeze_dim::<3>(0).expand([b, q, d]);
        let pos = self.positional_encoding().unsqueeze_dim::<3>(0).expand([b, q, d]);
        let prev = match previous {
            Some(p) => {
                if p.bev.dims() != [b, q, d] {
                    return Err(ModelError::Input(format!("previous BEV is {:?}, not {:?}", p.bev.dims(), [b, q, d])));
                }
                Some(align_previous(p.bev.clone().to_device(&device), &grid, p.motion))
            }
            None => None,
        };
        let x = self.tsa.forward(queries, pos.clone(), prev, &grid);
        let x = self.norm1.forward(x);
        let feats = self.image_features(images);
        let proj = PillarProjection::new(cameras, &self.pillar_points);
        let x = self.sca.forward(x.clone() + pos, x, &feats, &proj);
        let x = self.norm2.forward(x);
        let f = self.ffn2.forward(activation::relu(self.ffn1.forward(x.clone())));
        Ok(self.norm3.forward(x + f))
    }
}
