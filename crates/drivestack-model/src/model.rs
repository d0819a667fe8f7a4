//! The whole Qwen3-VL: vision tower + text decoder, the image-embedding scatter, MRoPE positions, the DeepStack
//! add, full forward passes (with or without a KV cache) and one-token decode steps.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};

use crate::config::Qwen3VlConfig;
use crate::error::{ModelError, Result};
use crate::layers::tensor_from;
use crate::positions::{mrope_tables, rope_index, PositionIds, IMAGE, TEXT, VIDEO};
use crate::text::{DeepStackInput, KvCache, LayerContext, TextModel};
use crate::trace::Trace;
use crate::vision::VisionTower;
use crate::weights::{HostTensor, WeightMap};

/// The model.
#[derive(Module, Debug)]
pub struct Qwen3Vl {
    /// Vision tower and mergers.
    pub visual: VisionTower,
    /// Text decoder and head.
    pub text: TextModel,
    /// The configuration.
    #[module(skip)]
    pub config: Qwen3VlConfig,
}

/// Inputs of one forward pass (a batch of prompts of equal length; pad with `attention_mask`).
#[derive(Debug, Clone, Default)]
pub struct ModelInputs {
    /// Token ids `[B][L]`.
    pub input_ids: Vec<Vec<u32>>,
    /// 1 for real tokens, 0 for padding, `[B][L]`; `None` = all real.
    pub attention_mask: Option<Vec<Vec<i64>>>,
    /// Modality per token (0 text, 1 image, 2 video); `None` = derived from the placeholder ids.
    pub mm_token_type_ids: Option<Vec<Vec<u8>>>,
    /// `pixel_values` `[N, C*TP*P*P]` of all images, in prompt order.
    pub pixel_values: Option<HostTensor>,
    /// `(t, h, w)` patch grid of each image.
    pub image_grid_thw: Vec<[usize; 3]>,
}

/// What a forward pass returns.
pub struct ForwardOutput {
    /// Logits `[B, L, V]`.
    pub logits: Tensor<3>,
    /// Final-norm hidden states `[B, L, D]`.
    pub hidden: Tensor<3>,
    /// The MRoPE positions used.
    pub positions: PositionIds,
}

impl Qwen3Vl {
    /// Builds the model from a config and weights under canonical names.
    pub fn from_weights(config: Qwen3VlConfig, w: &WeightMap, device: &Device) -> Result<Self> {
        config.validate()?;
        let visual = VisionTower::load(w, &config.vision, device)?;
        let text = TextModel::load(w, &config.text, config.tie_word_embeddings, device)?;
        Ok(Qwen3Vl { visual, text, config })
    }

    /// Loads `config.json` and the safetensors weights of a Hugging Face checkpoint directory.
    pub fn load_dir(dir: &Path, device: &Device) -> Result<Self> {
        let config = Qwen3VlConfig::from_file(&dir.join("config.json"))?;
        let w = WeightMap::load_dir(dir)?;
        Self::from_weights(config, &w, device)
    }

    /// Every tensor under its Hugging Face name and layout (no `lm_head.weight` when tied).
    pub fn export(&self) -> Vec<(String, HostTensor)> {
        let mut out = Vec::new();
        self.visual.export(&mut out);
        self.text.export(&mut out);
        out
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.text.embed_tokens.val().device()
    }

    fn token_types(&self, inputs: &ModelInputs) -> Result<Vec<Vec<u8>>> {
        if let Some(t) = &inputs.mm_token_type_ids {
            return Ok(t.clone());
        }
        let (img, vid) = (self.config.image_token_id, self.config.video_token_id);
        Ok(inputs
            .input_ids
            .iter()
            .map(|row| {
                row.iter()
                    .map(|&id| {
                        if id == img {
                            IMAGE
                        } else if id == vid {
                            VIDEO
                        } else {
                            TEXT
                        }
                    })
                    .collect()
            })
            .collect())
    }

    /// A full forward pass over the prompt (the prefill). With `cache`, the keys and values of every layer are
    /// stored for decoding (the cache must be empty). With `trace`, the reference's intermediates are recorded.
    pub fn forward(
        &self,
        inputs: &ModelInputs,
        cache: Option<&mut KvCache>,
        mut trace: Option<&mut Trace>,
    ) -> Result<ForwardOutput> {
        let device = self.device();
        let b = inputs.input_ids.len();
        let l = inputs.input_ids.first().map_or(0, Vec::len);
        if b == 0 || l == 0 || inputs.input_ids.iter().any(|r| r.len() != l) {
            return Err(ModelError::Input("input_ids must be a non-empty rectangle".into()));
        }
        let vocab = self.config.text.vocab_size as u32;
        if let Some(bad) = inputs.input_ids.iter().flatten().find(|&&x| x >= vocab) {
            return Err(ModelError::Input(format!("token id {bad} >= vocab size {vocab}")));
        }
        let types = self.token_types(inputs)?;
        if types.len() != b || types.iter().any(|r| r.len() != l) {
            return Err(ModelError::Input("mm_token_type_ids must have the shape of input_ids".into()));
        }
        let positions = rope_index(
            &types,
            inputs.attention_mask.as_deref(),
            &inputs.image_grid_thw,
            self.config.vision.spatial_merge_size,
        )?;
        let d = self.config.text.hidden_size;
        let mut h = self.text.embed(&inputs.input_ids, &device);

        // Image embeddings replace the placeholder rows, in sequence order; DeepStack rows are placed likewise.
        let visual_rows: Vec<usize> = (0..b * l).filter(|&i| types[i / l][i % l] == IMAGE).collect();
        let mut deepstack = None;
        if let Some(pv) = &inputs.pixel_values {
            if pv.shape.len() != 2 {
                return Err(ModelError::Input(format!("pixel_values has shape {:?}, not 2-D", pv.shape)));
            }
            let pixels = tensor_from(pv.data.clone(), [pv.shape[0], pv.shape[1]], &device);
            let vis = self.visual.forward(pixels, &inputs.image_grid_thw, trace.as_deref_mut())?;
            let n_tok = vis.embeds.dims()[0];
            if n_tok != visual_rows.len() {
                return Err(ModelError::Input(format!(
                    "the prompt has {} image tokens but the images give {n_tok}",
                    visual_rows.len()
                )));
            }
            let mut map = vec![0i64; b * l];
            let mut mask = vec![false; b * l * d];
            for (k, &row) in visual_rows.iter().enumerate() {
                map[row] = k as i64;
                mask[row * d..(row + 1) * d].iter_mut().for_each(|m| *m = true);
            }
            let map_t = Tensor::<1, Int>::from_data(TensorData::new(map, [b * l]), &device);
            let mask_t = Tensor::<3, Bool>::from_data(TensorData::new(mask, [b, l, d]), &device);
            let place = |x: Tensor<2>| -> Tensor<3> {
                let spread = x.select(0, map_t.clone()).reshape([b, l, d]);
                Tensor::zeros([b, l, d], &device).mask_where(mask_t.clone(), spread)
            };
            h = h.mask_where(mask_t.clone(), place(vis.embeds.clone()));
            deepstack = Some(DeepStackInput { placed: vis.deepstack.into_iter().map(place).collect() });
        } else if !visual_rows.is_empty() {
            return Err(ModelError::Input("the prompt has image tokens but no pixel_values".into()));
        }

        let (cos, sin) = mrope_tables(&self.config.text, &positions.ids);
        let hd = self.config.text.head_dim;
        if let Some(t) = trace.as_deref_mut() {
            t.tensors.insert("text.rope_cos".into(), HostTensor::new(vec![b, l, hd], cos.clone()));
            t.tensors.insert("text.rope_sin".into(), HostTensor::new(vec![b, l, hd], sin.clone()));
        }
        let padding: Option<Vec<Vec<bool>>> =
            inputs.attention_mask.as_ref().map(|m| m.iter().map(|r| r.iter().map(|&x| x == 0).collect()).collect());
        let past = cache.as_ref().map_or(0, |c| c.len);
        if past != 0 {
            return Err(ModelError::Input("forward() needs an empty cache; use decode() to extend one".into()));
        }
        let ctx = prefill_context(cos, sin, [b, l, hd], padding.as_deref(), &device);
        let mut cache = cache;
        if let Some(c) = cache.as_deref_mut() {
            c.rope_deltas = positions.rope_deltas.clone();
            c.key_padding = padding.clone();
        }
        let hidden = self.text.forward(h, &ctx, cache, deepstack.as_ref(), trace.as_deref_mut());
        let logits = self.text.head(hidden.clone());
        if let Some(t) = trace {
            t.put("logits", &logits);
        }
        Ok(ForwardOutput { logits, hidden, positions })
    }

    /// Feeds one new text token per row (`tokens[b]`) through the decoder with the cache; returns the logits
    /// `[B, V]`. Every new token gets position `cache position + rope_delta` on all three axes.
    pub fn decode(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor<2>> {
        let rows: Vec<Vec<u32>> = tokens.iter().map(|&t| vec![t]).collect();
        let logits = self.extend(&rows, cache)?;
        let [b, _, v] = logits.dims();
        Ok(logits.reshape([b, v]))
    }

    /// Feeds `T` new text tokens per row (`tokens[b]`, all rows of one length) through the decoder with the
    /// cache, causally (each new token sees the cache and the new tokens before it); returns the logits
    /// `[B, T, V]`, row `t` predicting the token after `tokens[b][t]`. Token `t` gets position
    /// `cache position + t + rope_delta` on all three axes, as `T` calls of [`Qwen3Vl::decode`] would give it: a
    /// teacher-forced continuation of a prefix in one pass (stage 2's log-probabilities of sampled tails).
    pub fn extend(&self, tokens: &[Vec<u32>], cache: &mut KvCache) -> Result<Tensor<3>> {
        let device = self.device();
        let b = tokens.len();
        if cache.batch() != b || cache.rope_deltas.len() != b {
            return Err(ModelError::Input(format!("decode of {b} rows on a cache of {} rows", cache.batch())));
        }
        let t = tokens.first().map_or(0, Vec::len);
        if t == 0 || tokens.iter().any(|r| r.len() != t) {
            return Err(ModelError::Input(format!(
                "extend needs rows of one non-zero length, got {:?}",
                tokens.iter().map(Vec::len).collect::<Vec<_>>()
            )));
        }
        let vocab = self.config.text.vocab_size as u32;
        if let Some(bad) = tokens.iter().flatten().find(|&&x| x >= vocab) {
            return Err(ModelError::Input(format!("token id {bad} >= vocab size {vocab}")));
        }
        let h = self.text.embed(tokens, &device);
        let past = cache.len;
        let pos: Vec<Vec<i64>> =
            cache.rope_deltas.iter().map(|&dlt| (0..t).map(|k| (past + k) as i64 + dlt).collect()).collect();
        let ids3 = vec![pos.clone(), pos.clone(), pos];
        let (cos, sin) = mrope_tables(&self.config.text, &ids3);
        let hd = self.config.text.head_dim;
        if let Some(p) = cache.key_padding.as_mut() {
            p.iter_mut().for_each(|r| r.extend(std::iter::repeat_n(false, t)));
        }
        let ctx = LayerContext {
            cos: tensor_from(cos, [b, t, hd], &device).unsqueeze_dim(1),
            sin: tensor_from(sin, [b, t, hd], &device).unsqueeze_dim(1),
            mask: causal_mask(b, t, past, cache.key_padding.as_deref(), &device),
        };
        let hidden = self.text.forward(h, &ctx, Some(cache), None, None);
        Ok(self.text.head(hidden))
    }
}

/// The layer context of a prefill from an empty cache: the MRoPE tables `cos`/`sin` (`[B, L, head_dim]`, host)
/// and the causal mask with `padding`'s keys masked.
pub(crate) fn prefill_context(
    cos: Vec<f32>,
    sin: Vec<f32>,
    [b, l, hd]: [usize; 3],
    padding: Option<&[Vec<bool>]>,
    device: &Device,
) -> LayerContext {
    LayerContext {
        cos: tensor_from(cos, [b, l, hd], device).unsqueeze_dim(1),
        sin: tensor_from(sin, [b, l, hd], device).unsqueeze_dim(1),
        mask: causal_mask(b, l, 0, padding, device),
    }
}

/// The causal (plus key-padding) mask `[B, 1, L, past+L]`, true where attention is not allowed.
pub(crate) fn causal_mask(
    b: usize,
    l: usize,
    past: usize,
    padding: Option<&[Vec<bool>]>,
    device: &Device,
) -> Option<Tensor<4, Bool>> {
    let s = past + l;
    let any_pad = padding.is_some_and(|p| p.iter().flatten().any(|&x| x));
    if l == 1 && !any_pad {
        return None;
    }
    let mut m = vec![false; b * l * s];
    for bi in 0..b {
        for i in 0..l {
            for j in 0..s {
                let pad = padding.is_some_and(|p| p[bi][j]);
                m[(bi * l + i) * s + j] = j > past + i || pad;
            }
        }
    }
    Some(Tensor::<4, Bool>::from_data(TensorData::new(m, [b, 1, l, s]), device))
}
