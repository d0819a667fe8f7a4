//! The Qwen3-VL vision tower (spec §2): patch embedding, the resampled learned position embedding, 2-D rotary,
//! pre-norm blocks with block-diagonal (per image) attention, the main merger and the DeepStack mergers.

use burn::module::{Module, Param};
use burn::tensor::{activation, Device, Int, Tensor, TensorData};

use crate::config::VisionConfig;
use crate::error::{ModelError, Result};
use crate::layers::{apply_rotary, gelu_erf, gelu_tanh, tensor_from, Dense, LayerNorm};
use crate::positions::{pos_embed_taps, vision_patch_coords, vision_rope_tables};
use crate::trace::Trace;
use crate::weights::{HostTensor, WeightMap};

const LN_EPS: f64 = 1e-6;

/// One vision block.
#[derive(Module, Debug)]
pub struct VisionBlock {
    /// Pre-attention LayerNorm.
    pub norm1: LayerNorm,
    /// Pre-MLP LayerNorm.
    pub norm2: LayerNorm,
    /// Fused q|k|v projection.
    pub qkv: Dense,
    /// Attention output projection.
    pub proj: Dense,
    /// MLP in.
    pub fc1: Dense,
    /// MLP out.
    pub fc2: Dense,
    /// Heads.
    pub heads: usize,
}

/// A patch merger: 2×2 patches -> one LLM token. `postshuffle` puts the LayerNorm after the concat (DeepStack).
#[derive(Module, Debug)]
pub struct Merger {
    /// LayerNorm over `D_v` (main) or `4 D_v` (DeepStack).
    pub norm: LayerNorm,
    /// `4 D_v -> 4 D_v`.
    pub fc1: Dense,
    /// `4 D_v -> D`.
    pub fc2: Dense,
    /// Norm after the 2×2 concat.
    pub postshuffle: bool,
    /// Patches merged into one token (`M²`).
    pub unit: usize,
}

/// The tower.
#[derive(Module, Debug)]
pub struct VisionTower {
    /// Patch embedding as a matrix `[C*TP*P*P, D_v]` (the Conv3d with kernel = stride, flattened).
    pub patch_embed: Dense,
    /// Learned position table `[S*S, D_v]`.
    pub pos_embed: Param<Tensor<2>>,
    /// Blocks.
    pub blocks: Vec<VisionBlock>,
    /// Main merger.
    pub merger: Merger,
    /// DeepStack mergers, one per tap.
    pub deepstack_mergers: Vec<Merger>,
    /// The configuration.
    #[module(skip)]
    pub config: VisionConfig,
}

/// Output of the tower for the images of one prompt.
pub struct VisionOutput {
    /// Image embeddings `[n_tokens, D]` (main merger), in image order.
    pub embeds: Tensor<2>,
    /// DeepStack features, one `[n_tokens, D]` per tap.
    pub deepstack: Vec<Tensor<2>>,
    /// The last block's output `[n_patches, D_v]`, what the main merger reads.
    pub hidden: Tensor<2>,
}

impl Merger {
    fn load(w: &WeightMap, p: &str, c: &VisionConfig, postshuffle: bool, device: &Device) -> Result<Self> {
        let unit = c.spatial_merge_size * c.spatial_merge_size;
        let wide = c.hidden_size * unit;
        let norm_d = if postshuffle { wide } else { c.hidden_size };
        Ok(Merger {
            norm: LayerNorm::load(w, &format!("{p}.norm"), norm_d, LN_EPS, device)?,
            fc1: Dense::load(w, &format!("{p}.linear_fc1"), wide, wide, true, device)?,
            fc2: Dense::load(w, &format!("{p}.linear_fc2"), wide, c.out_hidden_size, true, device)?,
            postshuffle,
            unit,
        })
    }

    fn export(&self, p: &str, out: &mut Vec<(String, HostTensor)>) {
        self.norm.export(&format!("{p}.norm"), out);
        self.fc1.export(&format!("{p}.linear_fc1"), out);
        self.fc2.export(&format!("{p}.linear_fc2"), out);
    }

    /// `[N, D_v] -> [N / M², D]` (rows in merge-block order); also returns the main merger's per-patch norm output
    /// for tracing.
    pub fn forward(&self, x: Tensor<2>) -> (Tensor<2>, Option<Tensor<2>>) {
        let [n, d] = x.dims();
        let (x, normed) = if self.postshuffle {
            (self.norm.forward(x.reshape([n / self.unit, d * self.unit])), None)
        } else {
            let normed = self.norm.forward(x);
            (normed.clone().reshape([n / self.unit, d * self.unit]), Some(normed))
        };
        (self.fc2.forward(gelu_erf(self.fc1.forward(x))), normed)
    }
}

impl VisionBlock {
    fn load(w: &WeightMap, i: usize, c: &VisionConfig, device: &Device) -> Result<Self> {
        let p = format!("model.visual.blocks.{i}");
        let d = c.hidden_size;
        Ok(VisionBlock {
            norm1: LayerNorm::load(w, &format!("{p}.norm1"), d, LN_EPS, device)?,
            norm2: LayerNorm::load(w, &format!("{p}.norm2"), d, LN_EPS, device)?,
            qkv: Dense::load(w, &format!("{p}.attn.qkv"), d, 3 * d, true, device)?,
            proj: Dense::load(w, &format!("{p}.attn.proj"), d, d, true, device)?,
            fc1: Dense::load(w, &format!("{p}.mlp.linear_fc1"), d, c.intermediate_size, true, device)?,
            fc2: Dense::load(w, &format!("{p}.mlp.linear_fc2"), c.intermediate_size, d, true, device)?,
            heads: c.num_heads,
        })
    }

    fn export(&self, i: usize, out: &mut Vec<(String, HostTensor)>) {
        let p = format!("model.visual.blocks.{i}");
        self.norm1.export(&format!("{p}.norm1"), out);
        self.norm2.export(&format!("{p}.norm2"), out);
        self.qkv.export(&format!("{p}.attn.qkv"), out);
        self.proj.export(&format!("{p}.attn.proj"), out);
        self.fc1.export(&format!("{p}.mlp.linear_fc1"), out);
        self.fc2.export(&format!("{p}.mlp.linear_fc2"), out);
    }

    fn forward(
        &self,
        i: usize,
        h: Tensor<2>,
        cos: &Tensor<3>,
        sin: &Tensor<3>,
        segments: &[(usize, usize)],
        trace: Option<&mut Trace>,
    ) -> Tensor<2> {
        let [n, d] = h.dims();
        let hd = d / self.heads;
        let x = self.norm1.forward(h.clone());
        let qkv = self.qkv.forward(x.clone()).reshape([n, 3, self.heads, hd]);
        let q = qkv.clone().narrow(1, 0, 1).reshape([n, self.heads, hd]);
        let k = qkv.clone().narrow(1, 1, 1).reshape([n, self.heads, hd]);
        let v = qkv.narrow(1, 2, 1).reshape([n, self.heads, hd]);
        let q = apply_rotary(q, cos.clone(), sin.clone()).swap_dims(0, 1);
        let k = apply_rotary(k, cos.clone(), sin.clone()).swap_dims(0, 1);
        let v = v.swap_dims(0, 1);
        let scale = (hd as f64).powf(-0.5);
        let parts: Vec<Tensor<2>> = segments
            .iter()
            .map(|&(start, len)| {
                let qs = q.clone().narrow(1, start, len);
                let ks = k.clone().narrow(1, start, len);
                let vs = v.clone().narrow(1, start, len);
                let p = activation::softmax(qs.matmul(ks.swap_dims(1, 2)).mul_scalar(scale), 2);
                p.matmul(vs).swap_dims(0, 1).reshape([len, d])
            })
            .collect();
        let a = if parts.len() == 1 { parts.into_iter().next().expect("one segment") } else { Tensor::cat(parts, 0) };
        let attn = self.proj.forward(a);
        let h = h + attn.clone();
        let x2 = self.norm2.forward(h.clone());
        let mlp = self.fc2.forward(gelu_tanh(self.fc1.forward(x2.clone())));
        let out = h + mlp.clone();
        if let Some(t) = trace {
            t.put(format!("vision.block.{i}.norm1"), &x);
            t.put(format!("vision.block.{i}.attn"), &attn);
            t.put(format!("vision.block.{i}.norm2"), &x2);
            t.put(format!("vision.block.{i}.mlp"), &mlp);
            t.put(format!("vision.block.{i}.out"), &out);
        }
        out
    }
}

impl VisionTower {
    /// Loads the tower from canonical names (`model.visual.*`).
    pub fn load(w: &WeightMap, c: &VisionConfig, device: &Device) -> Result<Self> {
        let d = c.hidden_size;
        let (tp, p, ch) = (c.temporal_patch_size, c.patch_size, c.in_channels);
        let conv = w.get("model.visual.patch_embed.proj.weight", &[d, ch, tp, p, p])?;
        let k = c.patch_dim();
        let weight = tensor_from(crate::weights::transpose(&conv.data, d, k), [k, d], device);
        let bias = w.tensor("model.visual.patch_embed.proj.bias", [d], device)?;
        let patch_embed = Dense { weight: Param::from_tensor(weight), bias: Some(Param::from_tensor(bias)) };
        let pos_embed =
            Param::from_tensor(w.tensor("model.visual.pos_embed.weight", [c.num_position_embeddings, d], device)?);
        let blocks = (0..c.depth).map(|i| VisionBlock::load(w, i, c, device)).collect::<Result<Vec<_>>>()?;
        let merger = Merger::load(w, "model.visual.merger", c, false, device)?;
        let deepstack_mergers = (0..c.deepstack_visual_indexes.len())
            .map(|k| Merger::load(w, &format!("model.visual.deepstack_merger_list.{k}"), c, true, device))
            .collect::<Result<Vec<_>>>()?;
        Ok(VisionTower { patch_embed, pos_embed, blocks, merger, deepstack_mergers, config: c.clone() })
    }

    /// Appends every tensor in Hugging Face names and layout.
    pub fn export(&self, out: &mut Vec<(String, HostTensor)>) {
        let c = &self.config;
        let w = HostTensor::from_tensor(self.patch_embed.weight.val());
        let (k, d) = (w.shape[0], w.shape[1]);
        out.push((
            "model.visual.patch_embed.proj.weight".into(),
            HostTensor::new(
                vec![d, c.in_channels, c.temporal_patch_size, c.patch_size, c.patch_size],
                crate::weights::transpose(&w.data, k, d),
            ),
        ));
        if let Some(b) = &self.patch_embed.bias {
            out.push(("model.visual.patch_embed.proj.bias".into(), HostTensor::from_tensor(b.val())));
        }
        out.push(("model.visual.pos_embed.weight".into(), HostTensor::from_tensor(self.pos_embed.val())));
        for (i, b) in self.blocks.iter().enumerate() {
            b.export(i, out);
        }
        self.merger.export("model.visual.merger", out);
        for (k, m) in self.deepstack_mergers.iter().enumerate() {
            m.export(&format!("model.visual.deepstack_merger_list.{k}"), out);
        }
    }

    /// Runs the tower on `pixel_values` `[N, C*TP*P*P]` of the images with patch grids `grids`.
    pub fn forward(
        &self,
        pixel_values: Tensor<2>,
        grids: &[[usize; 3]],
        mut trace: Option<&mut Trace>,
    ) -> Result<VisionOutput> {
        let c = &self.config;
        let device = pixel_values.device();
        let [n, k] = pixel_values.dims();
        let m = c.spatial_merge_size;
        let expected: usize = grids.iter().map(|g| g[0] * g[1] * g[2]).sum();
        if k != c.patch_dim() || n != expected {
            return Err(ModelError::Input(format!(
                "pixel_values is [{n}, {k}], the grids {grids:?} need [{expected}, {}]",
                c.patch_dim()
            )));
        }
        if let Some(g) = grids.iter().find(|g| g[1] % m != 0 || g[2] % m != 0 || g[0] == 0) {
            return Err(ModelError::Input(format!("grid {g:?} is not divisible by the merge size {m}")));
        }
        let d = c.hidden_size;
        let patches = self.patch_embed.forward(pixel_values);
        // Learned position embedding, bilinearly resampled per image.
        let (idx, wts) = pos_embed_taps(c, grids);
        let idx_t = Tensor::<2, Int>::from_data(
            TensorData::new(idx.iter().flatten().map(|&x| x as i64).collect::<Vec<_>>(), [n, 4]),
            &device,
        );
        let w_t = tensor_from(wts.iter().flatten().copied().collect(), [n, 4], &device);
        let table = self.pos_embed.val();
        let mut pe = Tensor::<2>::zeros([n, d], &device);
        for tap in 0..4 {
            let rows = table.clone().select(0, idx_t.clone().narrow(1, tap, 1).reshape([n]));
            pe = pe + rows * w_t.clone().narrow(1, tap, 1);
        }
        let mut h = patches.clone() + pe.clone();
        let coords = vision_patch_coords(grids, m);
        let (cos, sin) = vision_rope_tables(c, &coords);
        let hd = c.head_dim();
        let cos_t = tensor_from(cos, [n, 1, hd], &device);
        let sin_t = tensor_from(sin, [n, 1, hd], &device);
        if let Some(t) = trace.as_deref_mut() {
            t.put("vision.patch_embed", &patches);
            t.put("vision.pos_embeds", &pe);
            t.put("vision.blocks_input", &h);
            t.put("vision.rope_cos", &cos_t.clone().reshape([n, hd]));
            t.put("vision.rope_sin", &sin_t.clone().reshape([n, hd]));
        }
        let mut segments = Vec::new();
        let mut start = 0;
        for g in grids {
            for _ in 0..g[0] {
                segments.push((start, g[1] * g[2]));
                start += g[1] * g[2];
            }
        }
        let mut deepstack = Vec::with_capacity(self.deepstack_mergers.len());
        for (i, block) in self.blocks.iter().enumerate() {
            h = block.forward(i, h, &cos_t, &sin_t, &segments, trace.as_deref_mut());
            if let Some(k) = c.deepstack_visual_indexes.iter().position(|&x| x == i) {
                let (f, _) = self.deepstack_mergers[k].forward(h.clone());
                if let Some(t) = trace.as_deref_mut() {
                    t.put(format!("vision.deepstack.{k}"), &f);
                }
                deepstack.push((k, f));
            }
        }
        deepstack.sort_by_key(|(k, _)| *k);
        let (embeds, normed) = self.merger.forward(h.clone());
        if let Some(t) = trace {
            if let Some(nm) = &normed {
                t.put("vision.merger.norm", nm);
            }
            t.put("vision.merger.out", &embeds);
        }
        Ok(VisionOutput { embeds, deepstack: deepstack.into_iter().map(|(_, f)| f).collect(), hidden: h })
    }
}
