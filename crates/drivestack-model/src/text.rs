//! The Qwen3 text decoder (spec §5): token embedding, decoder layers (RMSNorm, QK-norm, GQA attention with
//! interleaved MRoPE, SwiGLU), the DeepStack add after the first k layers, the final norm and the tied or untied
//! head. Attention reads and extends a [`KvCache`] when one is given.

use burn::module::{Module, Param};
use burn::tensor::{activation, Bool, Device, Tensor, TensorData};

use crate::config::TextConfig;
use crate::error::Result;
use crate::layers::{apply_rotary, silu_mul, Dense, RmsNorm};
use crate::trace::Trace;
use crate::weights::{HostTensor, WeightMap};

/// Keys (after QK-norm and rotary) and values of one layer: `[B, Hkv, S, hd]` each.
#[derive(Debug, Clone)]
pub struct LayerCache {
    /// Keys.
    pub k: Tensor<4>,
    /// Values.
    pub v: Tensor<4>,
}

/// The KV cache of every decoder layer plus what decoding needs to continue (sequence length, rope deltas).
#[derive(Debug, Clone)]
pub struct KvCache {
    /// One entry per layer (`None` before the first forward).
    pub layers: Vec<Option<LayerCache>>,
    /// Tokens held (the next token's cache position).
    pub len: usize,
    /// Per-row `max(position) + 1 - L` of the prompt: decode position = cache position + delta.
    pub rope_deltas: Vec<i64>,
    /// Per-row key padding mask over the held tokens (true = padding), when the prompt had padding.
    pub key_padding: Option<Vec<Vec<bool>>>,
}

impl KvCache {
    /// An empty cache for `layers` layers.
    pub fn new(layers: usize) -> Self {
        KvCache { layers: vec![None; layers], len: 0, rope_deltas: Vec::new(), key_padding: None }
    }

    /// Rows (batch size) held.
    pub fn batch(&self) -> usize {
        self.layers.iter().flatten().next().map(|c| c.k.dims()[0]).unwrap_or(0)
    }

    /// Repeats row `row` of the cache `n` times: `n` continuations of one prefix share its keys and values
    /// without recomputing them.
    pub fn fork(&self, row: usize, n: usize) -> KvCache {
        let pick = |t: &Tensor<4>| {
            let [_, h, s, d] = t.dims();
            t.clone().narrow(0, row, 1).expand([n, h, s, d])
        };
        KvCache {
            layers: self
                .layers
                .iter()
                .map(|c| c.as_ref().map(|c| LayerCache { k: pick(&c.k), v: pick(&c.v) }))
                .collect(),
            len: self.len,
            rope_deltas: vec![self.rope_deltas.get(row).copied().unwrap_or(0); n],
            key_padding: self.key_padding.as_ref().map(|p| vec![p[row].clone(); n]),
        }
    }
}

/// One decoder layer.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    /// Pre-attention RMSNorm.
    pub input_layernorm: RmsNorm,
    /// Query projection `D -> Hq*hd`.
    pub q_proj: Dense,
    /// Key projection `D -> Hkv*hd`.
    pub k_proj: Dense,
    /// Value projection `D -> Hkv*hd`.
    pub v_proj: Dense,
    /// Output projection `Hq*hd -> D`.
    pub o_proj: Dense,
    /// Per-head RMSNorm of q (over head_dim), before rotary.
    pub q_norm: RmsNorm,
    /// Per-head RMSNorm of k.
    pub k_norm: RmsNorm,
    /// Pre-MLP RMSNorm.
    pub post_attention_layernorm: RmsNorm,
    /// SwiGLU gate.
    pub gate_proj: Dense,
    /// SwiGLU up.
    pub up_proj: Dense,
    /// SwiGLU down.
    pub down_proj: Dense,
    /// Query heads.
    pub heads: usize,
    /// Key / value heads.
    pub kv_heads: usize,
    /// Per-head width.
    pub head_dim: usize,
}

/// Per-forward inputs that every layer shares.
pub struct LayerContext {
    /// Rotary cos `[B, 1, L, hd]`.
    pub cos: Tensor<4>,
    /// Rotary sin `[B, 1, L, hd]`.
    pub sin: Tensor<4>,
    /// Positions to mask (true = masked) `[B, 1, L, S]`, or `None` when nothing is masked (one decode token).
    pub mask: Option<Tensor<4, Bool>>,
}

impl DecoderLayer {
    fn load(w: &WeightMap, c: &TextConfig, i: usize, device: &Device) -> Result<Self> {
        let p = format!("model.language_model.layers.{i}");
        let (d, hd, hq, hkv) = (c.hidden_size, c.head_dim, c.num_attention_heads, c.num_key_value_heads);
        let b = c.attention_bias;
        let eps = c.rms_norm_eps;
        Ok(DecoderLayer {
            input_layernorm: RmsNorm::load(w, &format!("{p}.input_layernorm"), d, eps, device)?,
            q_proj: Dense::load(w, &format!("{p}.self_attn.q_proj"), d, hq * hd, b, device)?,
            k_proj: Dense::load(w, &format!("{p}.self_attn.k_proj"), d, hkv * hd, b, device)?,
            v_proj: Dense::load(w, &format!("{p}.self_attn.v_proj"), d, hkv * hd, b, device)?,
            o_proj: Dense::load(w, &format!("{p}.self_attn.o_proj"), hq * hd, d, b, device)?,
            q_norm: RmsNorm::load(w, &format!("{p}.self_attn.q_norm"), hd, eps, device)?,
            k_norm: RmsNorm::load(w, &format!("{p}.self_attn.k_norm"), hd, eps, device)?,
            post_attention_layernorm: RmsNorm::load(w, &format!("{p}.post_attention_layernorm"), d, eps, device)?,
            gate_proj: Dense::load(w, &format!("{p}.mlp.gate_proj"), d, c.intermediate_size, false, device)?,
            up_proj: Dense::load(w, &format!("{p}.mlp.up_proj"), d, c.intermediate_size, false, device)?,
            down_proj: Dense::load(w, &format!("{p}.mlp.down_proj"), c.intermediate_size, d, false, device)?,
            heads: hq,
            kv_heads: hkv,
            head_dim: hd,
        })
    }

    fn export(&self, i: usize, out: &mut Vec<(String, HostTensor)>) {
        let p = format!("model.language_model.layers.{i}");
        self.input_layernorm.export(&format!("{p}.input_layernorm"), out);
        self.q_proj.export(&format!("{p}.self_attn.q_proj"), out);
        self.k_proj.export(&format!("{p}.self_attn.k_proj"), out);
        self.v_proj.export(&format!("{p}.self_attn.v_proj"), out);
        self.o_proj.export(&format!("{p}.self_attn.o_proj"), out);
        self.q_norm.export(&format!("{p}.self_attn.q_norm"), out);
        self.k_norm.export(&format!("{p}.self_attn.k_norm"), out);
        self.post_attention_layernorm.export(&format!("{p}.post_attention_layernorm"), out);
        self.gate_proj.export(&format!("{p}.mlp.gate_proj"), out);
        self.up_proj.export(&format!("{p}.mlp.up_proj"), out);
        self.down_proj.export(&format!("{p}.mlp.down_proj"), out);
    }

    /// One layer on `h` `[B, L, D]`; appends this step's keys/values to `cache` when given.
    pub fn forward(
        &self,
        i: usize,
        h: Tensor<3>,
        ctx: &LayerContext,
        cache: Option<&mut Option<LayerCache>>,
        trace: Option<&mut Trace>,
    ) -> Tensor<3> {
        self.forward_attn(i, h, ctx, cache, trace, false).0
    }

    /// [`DecoderLayer::forward`] that also returns the attention probabilities `[B, Hq, L, S]` (after the mask and
    /// softmax, over all `S` held keys) when `want_probs`. The computation is the same either way: the
    /// probabilities are a tensor the attention computes anyway.
    pub fn forward_attn(
        &self,
        i: usize,
        h: Tensor<3>,
        ctx: &LayerContext,
        cache: Option<&mut Option<LayerCache>>,
        mut trace: Option<&mut Trace>,
        want_probs: bool,
    ) -> (Tensor<3>, Option<Tensor<4>>) {
        let [b, l, _] = h.dims();
        let (hq, hkv, hd) = (self.heads, self.kv_heads, self.head_dim);
        let g = hq / hkv;
        let x = self.input_layernorm.forward(h.clone());
        let q = self.q_proj.forward(x.clone());
        let k = self.k_proj.forward(x.clone());
        let v = self.v_proj.forward(x.clone());
        if let Some(t) = trace.as_deref_mut() {
            t.put(format!("text.layer.{i}.input_layernorm"), &x);
            if i == 0 {
                t.put("text.layer.0.self_attn.q_proj", &q);
                t.put("text.layer.0.self_attn.k_proj", &k);
                t.put("text.layer.0.self_attn.v_proj", &v);
            }
        }
        let q = self.q_norm.forward(q.reshape([b, l, hq, hd]));
        let k = self.k_norm.forward(k.reshape([b, l, hkv, hd]));
        if let Some(t) = trace.as_deref_mut() {
            if i == 0 {
                t.put("text.layer.0.self_attn.q_norm", &q);
                t.put("text.layer.0.self_attn.k_norm", &k);
            }
        }
        let q = apply_rotary(q.swap_dims(1, 2), ctx.cos.clone(), ctx.sin.clone());
        let k = apply_rotary(k.swap_dims(1, 2), ctx.cos.clone(), ctx.sin.clone());
        let v = v.reshape([b, l, hkv, hd]).swap_dims(1, 2);
        let (k, v) = match cache {
            Some(slot) => {
                let (k, v) = match slot.take() {
                    Some(past) => (Tensor::cat(vec![past.k, k], 2), Tensor::cat(vec![past.v, v], 2)),
                    None => (k, v),
                };
                *slot = Some(LayerCache { k: k.clone(), v: v.clone() });
                (k, v)
            }
            None => (k, v),
        };
        let s = k.dims()[2];
        // GQA without copying K/V: the g query heads of kv head j are contiguous, so fold them into the rows.
        let qg = q.reshape([b, hkv, g * l, hd]);
        let scores = qg.matmul(k.swap_dims(2, 3)).mul_scalar((hd as f64).powf(-0.5)).reshape([b, hq, l, s]);
        let scores = match &ctx.mask {
            Some(m) => scores.mask_fill(m.clone(), f32::MIN),
            None => scores,
        };
        let probs4 = activation::softmax(scores, 3);
        let kept = want_probs.then(|| probs4.clone());
        let probs = probs4.reshape([b, hkv, g * l, s]);
        let a = probs.matmul(v).reshape([b, hq, l, hd]).swap_dims(1, 2).reshape([b, l, hq * hd]);
        let attn = self.o_proj.forward(a);
        let h = h + attn.clone();
        let x = self.post_attention_layernorm.forward(h.clone());
        let mlp = self.down_proj.forward(silu_mul(self.gate_proj.forward(x.clone()), self.up_proj.forward(x.clone())));
        if let Some(t) = trace {
            t.put(format!("text.layer.{i}.self_attn"), &attn);
            t.put(format!("text.layer.{i}.post_attention_layernorm"), &x);
            t.put(format!("text.layer.{i}.mlp"), &mlp);
        }
        (h + mlp, kept)
    }
}

/// DeepStack features to add at the visual positions after the first layers (prefill only).
pub struct DeepStackInput {
    /// Per tap k (added after layer k): `[B, L, D]` with the tap's rows placed at the visual positions (zeros
    /// elsewhere, so the add leaves text rows bit-identical).
    pub placed: Vec<Tensor<3>>,
}

/// The text model: embedding, layers, final norm and head.
#[derive(Module, Debug)]
pub struct TextModel {
    /// Token embedding `[V, D]`.
    pub embed_tokens: Param<Tensor<2>>,
    /// Decoder layers.
    pub layers: Vec<DecoderLayer>,
    /// Final RMSNorm.
    pub norm: RmsNorm,
    /// Output head `[D, V]` (transposed), for untied checkpoints. A tied decoder has none: its head is
    /// `embed_tokens` itself, so training updates one shared matrix as in Hugging Face.
    pub lm_head: Option<Param<Tensor<2>>>,
}

impl TextModel {
    /// Loads the decoder from canonical names; a tied head reuses `embed_tokens`.
    pub fn load(w: &WeightMap, c: &TextConfig, tied: bool, device: &Device) -> Result<Self> {
        let (v, d) = (c.vocab_size, c.hidden_size);
        let embed = w.tensor("model.language_model.embed_tokens.weight", [v, d], device)?;
        let lm_head = if tied { None } else { Some(Param::from_tensor(w.matrix_t("lm_head.weight", v, d, device)?)) };
        let layers =
            (0..c.num_hidden_layers).map(|i| DecoderLayer::load(w, c, i, device)).collect::<Result<Vec<_>>>()?;
        Ok(TextModel {
            embed_tokens: Param::from_tensor(embed),
            layers,
            norm: RmsNorm::load(w, "model.language_model.norm", d, c.rms_norm_eps, device)?,
            lm_head,
        })
    }

    /// Appends every tensor in Hugging Face names and layout.
    pub fn export(&self, out: &mut Vec<(String, HostTensor)>) {
        out.push(("model.language_model.embed_tokens.weight".into(), HostTensor::from_tensor(self.embed_tokens.val())));
        for (i, l) in self.layers.iter().enumerate() {
            l.export(i, out);
        }
        self.norm.export("model.language_model.norm", out);
        if let Some(head) = &self.lm_head {
            let h = HostTensor::from_tensor(head.val());
            let (d, v) = (h.shape[0], h.shape[1]);
            out.push(("lm_head.weight".into(), HostTensor::new(vec![v, d], crate::weights::transpose(&h.data, d, v))));
        }
    }

    /// Embeds token ids `[B][L]` to `[B, L, D]`.
    pub fn embed(&self, ids: &[Vec<u32>], device: &Device) -> Tensor<3> {
        let b = ids.len();
        let l = ids.first().map_or(0, Vec::len);
        let flat: Vec<i64> = ids.iter().flatten().map(|&x| x as i64).collect();
        let idx = Tensor::<1, burn::tensor::Int>::from_data(TensorData::new(flat, [b * l]), device);
        let d = self.embed_tokens.dims()[1];
        self.embed_tokens.val().select(0, idx).reshape([b, l, d])
    }

    /// Runs the layers and the final norm on `h` `[B, L, D]`; returns the final-norm output.
    pub fn forward(
        &self,
        h: Tensor<3>,
        ctx: &LayerContext,
        cache: Option<&mut KvCache>,
        deepstack: Option<&DeepStackInput>,
        trace: Option<&mut Trace>,
    ) -> Tensor<3> {
        self.forward_attn(h, ctx, cache, deepstack, trace, &[]).0
    }

    /// [`TextModel::forward`] that also returns the attention probabilities `[B, Hq, L, S]` of the layers in
    /// `attention_layers`, as `(layer, probabilities)` in layer order (the computation is the same either way).
    pub fn forward_attn(
        &self,
        mut h: Tensor<3>,
        ctx: &LayerContext,
        mut cache: Option<&mut KvCache>,
        deepstack: Option<&DeepStackInput>,
        mut trace: Option<&mut Trace>,
        attention_layers: &[usize],
    ) -> (Tensor<3>, Vec<(usize, Tensor<4>)>) {
        let l = h.dims()[1];
        let mut maps = Vec::new();
        for (i, layer) in self.layers.iter().enumerate() {
            if let Some(t) = trace.as_deref_mut() {
                t.put(format!("text.layer.{i}.in"), &h);
            }
            let slot = cache.as_deref_mut().map(|c| &mut c.layers[i]);
            let (out, probs) = layer.forward_attn(i, h, ctx, slot, trace.as_deref_mut(), attention_layers.contains(&i));
            h = out;
            maps.extend(probs.map(|p| (i, p)));
            if let Some(t) = trace.as_deref_mut() {
                t.put(format!("text.layer.{i}.out"), &h);
            }
            if let Some(ds) = deepstack {
                if let Some(p) = ds.placed.get(i) {
                    h = h + p.clone();
                }
            }
        }
        if let Some(c) = cache {
            c.len += l;
        }
        let out = self.norm.forward(h);
        if let Some(t) = trace {
            t.put("text.final_norm", &out);
        }
        (out, maps)
    }

    /// Logits `[B, L, V]` from final-norm hidden states.
    pub fn head(&self, h: Tensor<3>) -> Tensor<3> {
        match &self.lm_head {
            Some(head) => burn::tensor::module::linear(h, head.val(), None),
            None => {
                let [b, l, d] = h.dims();
                let v = self.embed_tokens.dims()[0];
                h.reshape([b * l, d]).matmul(self.embed_tokens.val().transpose()).reshape([b, l, v])
            }
        }
    }
}
