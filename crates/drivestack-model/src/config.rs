//! Model configuration: what `config.json` of a Hugging Face Qwen3-VL checkpoint says, read in both rope
//! dialects (the hub's `rope_scaling` + `rope_theta` and the v5 `rope_parameters`), written back in the v5 form,
//! and the presets of the project (`tiny`, `small`, `qwen3-vl-2b`, `qwen3-vl-4b`).

use std::path::Path;

use serde_json::{json, Map, Value};

use crate::error::{ModelError, Result};

/// The Qwen3 text decoder's hyper-parameters (`text_config`).
#[derive(Debug, Clone, PartialEq)]
pub struct TextConfig {
    /// Hidden width `D`.
    pub hidden_size: usize,
    /// Number of decoder layers.
    pub num_hidden_layers: usize,
    /// Query heads.
    pub num_attention_heads: usize,
    /// Key / value heads (GQA: each serves `num_attention_heads / num_key_value_heads` query heads).
    pub num_key_value_heads: usize,
    /// Per-head width (`Hq * head_dim` may differ from `D`).
    pub head_dim: usize,
    /// SwiGLU inner width.
    pub intermediate_size: usize,
    /// Vocabulary size.
    pub vocab_size: usize,
    /// RMSNorm epsilon.
    pub rms_norm_eps: f64,
    /// Rotary base.
    pub rope_theta: f64,
    /// MRoPE frequency counts for (t, h, w); they sum to at most `head_dim / 2`.
    pub mrope_section: [usize; 3],
    /// Interleaved MRoPE (Qwen3-VL) rather than contiguous chunks (Qwen2-VL); only interleaved is implemented.
    pub mrope_interleaved: bool,
    /// Whether q/k/v/o projections have a bias.
    pub attention_bias: bool,
    /// Longest supported position.
    pub max_position_embeddings: usize,
    /// Begin-of-sequence id, if any.
    pub bos_token_id: Option<u32>,
    /// End-of-sequence id, if any.
    pub eos_token_id: Option<u32>,
}

/// The vision tower's hyper-parameters (`vision_config`).
#[derive(Debug, Clone, PartialEq)]
pub struct VisionConfig {
    /// Number of vision blocks.
    pub depth: usize,
    /// Vision hidden width `D_v`.
    pub hidden_size: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// MLP inner width.
    pub intermediate_size: usize,
    /// Spatial patch size `P`.
    pub patch_size: usize,
    /// Temporal patch size `TP`.
    pub temporal_patch_size: usize,
    /// Spatial merge size `M` (2×2 patches become one LLM token).
    pub spatial_merge_size: usize,
    /// Input channels (3).
    pub in_channels: usize,
    /// Output width of the mergers (= text hidden width).
    pub out_hidden_size: usize,
    /// Size of the learned position table (`S*S`).
    pub num_position_embeddings: usize,
    /// Vision blocks after which the DeepStack mergers tap (0-based, in order).
    pub deepstack_visual_indexes: Vec<usize>,
    /// Rotary base of the 2-D vision rotary.
    pub rope_theta: f64,
}

/// The whole model's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Qwen3VlConfig {
    /// Text decoder.
    pub text: TextConfig,
    /// Vision tower.
    pub vision: VisionConfig,
    /// `<|image_pad|>` id.
    pub image_token_id: u32,
    /// `<|video_pad|>` id.
    pub video_token_id: u32,
    /// `<|vision_start|>` id.
    pub vision_start_token_id: u32,
    /// `<|vision_end|>` id.
    pub vision_end_token_id: u32,
    /// Whether the output head reuses `embed_tokens` (no `lm_head.weight` stored).
    pub tie_word_embeddings: bool,
}

impl TextConfig {
    /// Query heads per key/value head.
    pub fn group_size(&self) -> usize {
        self.num_attention_heads / self.num_key_value_heads
    }
}

impl VisionConfig {
    /// Per-head width of the vision attention.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_heads
    }

    /// Flattened patch length `C * TP * P * P`.
    pub fn patch_dim(&self) -> usize {
        self.in_channels * self.temporal_patch_size * self.patch_size * self.patch_size
    }

    /// Side `S` of the learned position table.
    pub fn pos_side(&self) -> usize {
        (self.num_position_embeddings as f64).sqrt().round() as usize
    }
}

fn cfg_err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Config { path: path.to_path_buf(), message: message.into() }
}

struct Fields<'a> {
    path: &'a Path,
    section: &'a str,
    map: &'a Map<String, Value>,
}

impl Fields<'_> {
    fn get(&self, key: &str) -> Option<&Value> {
        self.map.get(key).filter(|v| !v.is_null())
    }

    fn usize(&self, key: &str) -> Result<usize> {
        self.usize_or(key, None)
    }

    fn usize_or(&self, key: &str, default: Option<usize>) -> Result<usize> {
        match self.get(key) {
            Some(v) => v
                .as_u64()
                .map(|x| x as usize)
                .ok_or_else(|| cfg_err(self.path, format!("{}.{key}: expected a non-negative integer", self.section))),
            None => default.ok_or_else(|| cfg_err(self.path, format!("{}.{key}: missing", self.section))),
        }
    }

    fn f64_or(&self, key: &str, default: Option<f64>) -> Result<f64> {
        match self.get(key) {
            Some(v) => {
                v.as_f64().ok_or_else(|| cfg_err(self.path, format!("{}.{key}: expected a number", self.section)))
            }
            None => default.ok_or_else(|| cfg_err(self.path, format!("{}.{key}: missing", self.section))),
        }
    }

    fn bool_or(&self, key: &str, default: bool) -> Result<bool> {
        match self.get(key) {
            Some(v) => {
                v.as_bool().ok_or_else(|| cfg_err(self.path, format!("{}.{key}: expected true or false", self.section)))
            }
            None => Ok(default),
        }
    }

    fn opt_u32(&self, key: &str) -> Result<Option<u32>> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Array(a)) => Ok(a.first().and_then(Value::as_u64).map(|x| x as u32)),
            Some(v) => v
                .as_u64()
                .map(|x| Some(x as u32))
                .ok_or_else(|| cfg_err(self.path, format!("{}.{key}: expected an integer", self.section))),
        }
    }

    fn sub(&self, key: &str) -> Option<&Map<String, Value>> {
        self.get(key).and_then(Value::as_object)
    }
}

impl Qwen3VlConfig {
    /// Reads `config.json` of a checkpoint directory (or the file itself).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
        Self::from_json_str(&text, path)
    }

    /// Parses the JSON text of a `config.json`; `path` only names the source in errors.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        let root: Value = serde_json::from_str(text).map_err(|e| cfg_err(path, format!("invalid JSON: {e}")))?;
        let root = root.as_object().ok_or_else(|| cfg_err(path, "top level is not an object"))?;
        let top = Fields { path, section: "config", map: root };
        let text_map = top.sub("text_config").ok_or_else(|| cfg_err(path, "config.text_config: missing"))?;
        let vision_map = top.sub("vision_config").ok_or_else(|| cfg_err(path, "config.vision_config: missing"))?;
        let t = Fields { path, section: "text_config", map: text_map };
        let v = Fields { path, section: "vision_config", map: vision_map };

        // Rope: v5 `rope_parameters` or the hub's `rope_scaling` + `rope_theta`.
        let (rope_map, rope_section) = match (t.sub("rope_parameters"), t.sub("rope_scaling")) {
            (Some(m), _) => (Some(m), "text_config.rope_parameters"),
            (None, Some(m)) => (Some(m), "text_config.rope_scaling"),
            (None, None) => (None, "text_config"),
        };
        let empty = Map::new();
        let r = Fields { path, section: rope_section, map: rope_map.unwrap_or(&empty) };
        if let Some(kind) = r.get("rope_type").or_else(|| r.get("type")).and_then(Value::as_str) {
            if kind != "default" && kind != "mrope" {
                return Err(cfg_err(path, format!("{rope_section}.rope_type: `{kind}` is not supported")));
            }
        }
        let rope_theta = match r.get("rope_theta") {
            Some(_) => r.f64_or("rope_theta", None)?,
            None => t.f64_or("rope_theta", Some(5_000_000.0))?,
        };
        let mrope_section = match r.get("mrope_section") {
            Some(Value::Array(a)) if a.len() == 3 => {
                let mut s = [0usize; 3];
                for (slot, x) in s.iter_mut().zip(a) {
                    *slot = x.as_u64().ok_or_else(|| {
                        cfg_err(path, format!("{rope_section}.mrope_section: expected three integers"))
                    })? as usize;
                }
                s
            }
            Some(_) => return Err(cfg_err(path, format!("{rope_section}.mrope_section: expected three integers"))),
            None => return Err(cfg_err(path, format!("{rope_section}.mrope_section: missing"))),
        };
        let mrope_interleaved = r.bool_or("mrope_interleaved", true)?;

        let hidden_size = t.usize("hidden_size")?;
        let num_attention_heads = t.usize("num_attention_heads")?;
        let tie = match top.get("tie_word_embeddings") {
            Some(_) => top.bool_or("tie_word_embeddings", true)?,
            None => t.bool_or("tie_word_embeddings", true)?,
        };
        let text = TextConfig {
            hidden_size,
            num_hidden_layers: t.usize("num_hidden_layers")?,
            num_attention_heads,
            num_key_value_heads: t.usize_or("num_key_value_heads", Some(num_attention_heads))?,
            head_dim: t.usize_or("head_dim", Some(hidden_size / num_attention_heads.max(1)))?,
            intermediate_size: t.usize("intermediate_size")?,
            vocab_size: t.usize("vocab_size")?,
            rms_norm_eps: t.f64_or("rms_norm_eps", Some(1e-6))?,
            rope_theta,
            mrope_section,
            mrope_interleaved,
            attention_bias: t.bool_or("attention_bias", false)?,
            max_position_embeddings: t.usize_or("max_position_embeddings", Some(262_144))?,
            bos_token_id: t.opt_u32("bos_token_id")?,
            eos_token_id: t.opt_u32("eos_token_id")?,
        };
        if let Some(act) = t.get("hidden_act").and_then(Value::as_str) {
            if act != "silu" {
                return Err(cfg_err(path, format!("text_config.hidden_act: `{act}` is not supported (silu only)")));
            }
        }
        if let Some(act) = v.get("hidden_act").and_then(Value::as_str) {
            if act != "gelu_pytorch_tanh" {
                return Err(cfg_err(
                    path,
                    format!("vision_config.hidden_act: `{act}` is not supported (gelu_pytorch_tanh only)"),
                ));
            }
        }
        let vision_rope = v.sub("rope_parameters");
        let vision_theta = match vision_rope.and_then(|m| m.get("rope_theta")).and_then(Value::as_f64) {
            Some(x) => x,
            None => v.f64_or("rope_theta", Some(10_000.0))?,
        };
        let deepstack_visual_indexes = match v.get("deepstack_visual_indexes") {
            Some(Value::Array(a)) => a
                .iter()
                .map(|x| {
                    x.as_u64().map(|x| x as usize).ok_or_else(|| {
                        cfg_err(path, "vision_config.deepstack_visual_indexes: expected integers".to_string())
                    })
                })
                .collect::<Result<Vec<_>>>()?,
            Some(_) => return Err(cfg_err(path, "vision_config.deepstack_visual_indexes: expected a list")),
            None => vec![8, 16, 24],
        };
        let vision = VisionConfig {
            depth: v.usize("depth")?,
            hidden_size: v.usize("hidden_size")?,
            num_heads: v.usize("num_heads")?,
            intermediate_size: v.usize("intermediate_size")?,
            patch_size: v.usize_or("patch_size", Some(16))?,
            temporal_patch_size: v.usize_or("temporal_patch_size", Some(2))?,
            spatial_merge_size: v.usize_or("spatial_merge_size", Some(2))?,
            in_channels: v.usize_or("in_channels", Some(3))?,
            out_hidden_size: v.usize_or("out_hidden_size", Some(hidden_size))?,
            num_position_embeddings: v.usize_or("num_position_embeddings", Some(2304))?,
            deepstack_visual_indexes,
            rope_theta: vision_theta,
        };
        let config = Qwen3VlConfig {
            text,
            vision,
            image_token_id: top.usize_or("image_token_id", Some(151_655))? as u32,
            video_token_id: top.usize_or("video_token_id", Some(151_656))? as u32,
            vision_start_token_id: top.usize_or("vision_start_token_id", Some(151_652))? as u32,
            vision_end_token_id: top.usize_or("vision_end_token_id", Some(151_653))? as u32,
            tie_word_embeddings: tie,
        };
        config.validate().map_err(|e| e.in_file(path))?;
        Ok(config)
    }

    /// Checks the relations between fields that the forward pass relies on.
    pub fn validate(&self) -> Result<()> {
        fn invalid(field: &str, message: impl Into<String>) -> ModelError {
            ModelError::invalid_config(field, message)
        }
        let t = &self.text;
        let v = &self.vision;
        let positive = [
            ("text_config.hidden_size", t.hidden_size),
            ("text_config.num_hidden_layers", t.num_hidden_layers),
            ("text_config.num_attention_heads", t.num_attention_heads),
            ("text_config.num_key_value_heads", t.num_key_value_heads),
            ("text_config.head_dim", t.head_dim),
            ("text_config.intermediate_size", t.intermediate_size),
            ("text_config.vocab_size", t.vocab_size),
            ("vision_config.depth", v.depth),
            ("vision_config.hidden_size", v.hidden_size),
            ("vision_config.num_heads", v.num_heads),
            ("vision_config.intermediate_size", v.intermediate_size),
            ("vision_config.patch_size", v.patch_size),
            ("vision_config.temporal_patch_size", v.temporal_patch_size),
            ("vision_config.spatial_merge_size", v.spatial_merge_size),
            ("vision_config.in_channels", v.in_channels),
            ("vision_config.num_position_embeddings", v.num_position_embeddings),
        ];
        for (name, x) in positive {
            if x == 0 {
                return Err(invalid(name, format!("{name}: must be positive")));
            }
        }
        if !t.num_attention_heads.is_multiple_of(t.num_key_value_heads) {
            return Err(invalid(
                "text_config.num_attention_heads",
                format!(
                    "text_config.num_attention_heads ({}) is not a multiple of num_key_value_heads ({})",
                    t.num_attention_heads, t.num_key_value_heads
                ),
            ));
        }
        if !t.head_dim.is_multiple_of(2) {
            return Err(invalid("text_config.head_dim", "text_config.head_dim: must be even"));
        }
        let sec: usize = t.mrope_section.iter().sum();
        if sec > t.head_dim / 2 {
            return Err(invalid(
                "text_config.mrope_section",
                format!("mrope_section {:?} sums to more than head_dim/2 = {}", t.mrope_section, t.head_dim / 2),
            ));
        }
        if !t.mrope_interleaved {
            return Err(invalid(
                "text_config.mrope_interleaved",
                "mrope_interleaved = false (Qwen2-VL chunked MRoPE) is not supported",
            ));
        }
        if !v.hidden_size.is_multiple_of(v.num_heads) || !v.head_dim().is_multiple_of(4) {
            return Err(invalid(
                "vision_config.num_heads",
                "vision_config: hidden_size / num_heads must be a multiple of 4",
            ));
        }
        let s = v.pos_side();
        if s * s != v.num_position_embeddings {
            return Err(invalid(
                "vision_config.num_position_embeddings",
                "vision_config.num_position_embeddings: must be a perfect square",
            ));
        }
        if v.out_hidden_size != t.hidden_size {
            return Err(invalid(
                "vision_config.out_hidden_size",
                format!(
                    "vision_config.out_hidden_size ({}) differs from text_config.hidden_size ({})",
                    v.out_hidden_size, t.hidden_size
                ),
            ));
        }
        if let Some(&bad) = v.deepstack_visual_indexes.iter().find(|&&i| i >= v.depth) {
            return Err(invalid(
                "vision_config.deepstack_visual_indexes",
                format!("vision_config.deepstack_visual_indexes: {bad} >= depth {}", v.depth),
            ));
        }
        if v.deepstack_visual_indexes.len() > t.num_hidden_layers {
            return Err(invalid("vision_config.deepstack_visual_indexes", "more DeepStack taps than text layers"));
        }
        Ok(())
    }

    /// The v5 `config.json` form (`rope_parameters`, `vision_config.model_type = qwen3_vl_vision`).
    pub fn to_json(&self) -> Value {
        let t = &self.text;
        let v = &self.vision;
        json!({
            "architectures": ["Qwen3VLForConditionalGeneration"],
            "dtype": "float32",
            "image_token_id": self.image_token_id,
            "model_type": "qwen3_vl",
            "text_config": {
                "attention_bias": t.attention_bias,
                "attention_dropout": 0.0,
                "bos_token_id": t.bos_token_id,
                "eos_token_id": t.eos_token_id,
                "head_dim": t.head_dim,
                "hidden_act": "silu",
                "hidden_size": t.hidden_size,
                "intermediate_size": t.intermediate_size,
                "max_position_embeddings": t.max_position_embeddings,
                "model_type": "qwen3_vl_text",
                "num_attention_heads": t.num_attention_heads,
                "num_hidden_layers": t.num_hidden_layers,
                "num_key_value_heads": t.num_key_value_heads,
                "rms_norm_eps": t.rms_norm_eps,
                "rope_parameters": {
                    "mrope_interleaved": t.mrope_interleaved,
                    "mrope_section": t.mrope_section,
                    "rope_theta": t.rope_theta,
                    "rope_type": "default"
                },
                "tie_word_embeddings": self.tie_word_embeddings,
                "use_cache": true,
                "vocab_size": t.vocab_size
            },
            "tie_word_embeddings": self.tie_word_embeddings,
            "video_token_id": self.video_token_id,
            "vision_config": {
                "deepstack_visual_indexes": v.deepstack_visual_indexes,
                "depth": v.depth,
                "hidden_act": "gelu_pytorch_tanh",
                "hidden_size": v.hidden_size,
                "in_channels": v.in_channels,
                "intermediate_size": v.intermediate_size,
                "model_type": "qwen3_vl_vision",
                "num_heads": v.num_heads,
                "num_position_embeddings": v.num_position_embeddings,
                "out_hidden_size": v.out_hidden_size,
                "patch_size": v.patch_size,
                "rope_parameters": {"rope_theta": v.rope_theta, "rope_type": "axial"},
                "spatial_merge_size": v.spatial_merge_size,
                "temporal_patch_size": v.temporal_patch_size
            },
            "vision_end_token_id": self.vision_end_token_id,
            "vision_start_token_id": self.vision_start_token_id
        })
    }

    /// A named preset: `tiny` (the parity reference's shape), `small` (CPU demo / bench), `qwen3-vl-2b`,
    /// `qwen3-vl-4b` (the paper's checkpoints, spec §0).
    pub fn preset(name: &str) -> Option<Self> {
        let base = |text: TextConfig, vision: VisionConfig, tie: bool, ids: [u32; 4]| Qwen3VlConfig {
            text,
            vision,
            image_token_id: ids[0],
            video_token_id: ids[1],
            vision_start_token_id: ids[2],
            vision_end_token_id: ids[3],
            tie_word_embeddings: tie,
        };
        let text = |d, layers, hq, hkv, hd, mlp, vocab, sec: [usize; 3], bos, eos| TextConfig {
            hidden_size: d,
            num_hidden_layers: layers,
            num_attention_heads: hq,
            num_key_value_heads: hkv,
            head_dim: hd,
            intermediate_size: mlp,
            vocab_size: vocab,
            rms_norm_eps: 1e-6,
            rope_theta: 5_000_000.0,
            mrope_section: sec,
            mrope_interleaved: true,
            attention_bias: false,
            max_position_embeddings: 262_144,
            bos_token_id: bos,
            eos_token_id: eos,
        };
        let vision = |depth, d, heads, mlp, npos, out, taps: &[usize]| VisionConfig {
            depth,
            hidden_size: d,
            num_heads: heads,
            intermediate_size: mlp,
            patch_size: 16,
            temporal_patch_size: 2,
            spatial_merge_size: 2,
            in_channels: 3,
            out_hidden_size: out,
            num_position_embeddings: npos,
            deepstack_visual_indexes: taps.to_vec(),
            rope_theta: 10_000.0,
        };
        let hub_ids = [151_655, 151_656, 151_652, 151_653];
        match name {
            "tiny" => {
                let mut t = text(64, 3, 4, 2, 32, 128, 256, [6, 5, 5], Some(243), Some(245));
                t.max_position_embeddings = 4096;
                Some(base(t, vision(4, 32, 2, 64, 64, 64, &[0, 2]), true, [248, 249, 246, 247]))
            }
            "small" => {
                let t = text(512, 8, 8, 4, 64, 1536, 4096, [12, 10, 10], Some(4000), Some(4002));
                Some(base(t, vision(8, 256, 4, 1024, 1024, 512, &[1, 3, 5]), true, [4005, 4006, 4003, 4004]))
            }
            "qwen3-vl-2b" => {
                let t = text(2048, 28, 16, 8, 128, 6144, 151_936, [24, 20, 20], Some(151_643), Some(151_645));
                Some(base(t, vision(24, 1024, 16, 4096, 2304, 2048, &[5, 11, 17]), true, hub_ids))
            }
            "qwen3-vl-4b" => {
                let t = text(2560, 36, 32, 8, 128, 9728, 151_936, [24, 20, 20], Some(151_643), Some(151_645));
                Some(base(t, vision(24, 1024, 16, 4096, 2304, 2560, &[5, 11, 17]), true, hub_ids))
            }
            _ => None,
        }
    }

    /// The names [`Qwen3VlConfig::preset`] knows.
    pub const PRESETS: [&'static str; 4] = ["tiny", "small", "qwen3-vl-2b", "qwen3-vl-4b"];
}

#[cfg(test)]
mod tests {
    use super::*;

    const REF: &str = "tests/reference/qwen3vl-tiny/model/config.json";

    fn reference_config() -> Qwen3VlConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(REF);
        Qwen3VlConfig::from_file(&path).expect("reference config loads")
    }

    #[test]
    fn reads_the_v5_reference_config() {
        let c = reference_config();
        assert_eq!(c, Qwen3VlConfig::preset("tiny").expect("preset"));
        assert_eq!(c.text.mrope_section, [6, 5, 5]);
        assert_eq!(c.vision.deepstack_visual_indexes, vec![0, 2]);
        assert_eq!(c.text.group_size(), 2);
        assert_eq!(c.vision.pos_side(), 8);
    }

    #[test]
    fn hub_dialect_rope_scaling_gives_the_same_config() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(REF);
        let text = std::fs::read_to_string(&path).expect("read");
        let mut v: Value = serde_json::from_str(&text).expect("json");
        let tc = v["text_config"].as_object_mut().expect("object");
        tc.remove("rope_parameters");
        tc.insert("rope_theta".into(), json!(5_000_000.0));
        tc.insert(
            "rope_scaling".into(),
            json!({"rope_type": "default", "mrope_section": [6, 5, 5], "mrope_interleaved": true}),
        );
        let vc = v["vision_config"].as_object_mut().expect("object");
        vc.remove("rope_parameters");
        vc.insert("model_type".into(), json!("qwen3_vl"));
        let hub = Qwen3VlConfig::from_json_str(&v.to_string(), &path).expect("hub dialect");
        assert_eq!(hub, reference_config());
    }

    #[test]
    fn round_trips_through_json() {
        for name in Qwen3VlConfig::PRESETS {
            let c = Qwen3VlConfig::preset(name).expect("preset");
            c.validate().expect("valid");
            let back = Qwen3VlConfig::from_json_str(&c.to_json().to_string(), Path::new("mem")).expect("parse");
            assert_eq!(back, c, "{name}");
        }
    }

    #[test]
    fn errors_name_the_field() {
        let c = Qwen3VlConfig::preset("tiny").expect("preset");
        let mut v = c.to_json();
        v["text_config"].as_object_mut().expect("object").remove("hidden_size");
        let e = Qwen3VlConfig::from_json_str(&v.to_string(), Path::new("x/config.json")).unwrap_err();
        assert!(e.to_string().contains("text_config.hidden_size: missing"), "{e}");
        let mut v = c.to_json();
        v["text_config"]["num_key_value_heads"] = json!(3);
        let e = Qwen3VlConfig::from_json_str(&v.to_string(), Path::new("x/config.json")).unwrap_err();
        assert!(e.to_string().contains("not a multiple"), "{e}");
        match &e {
            ModelError::InvalidConfig { path, field, .. } => {
                assert_eq!(
                    (path.as_deref(), field.as_str()),
                    (Some(Path::new("x/config.json")), "text_config.num_attention_heads")
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().starts_with("x/config.json: text_config.num_attention_heads ("), "{e}");
        let mut c = c;
        c.text.head_dim = 0;
        let e = c.validate().unwrap_err();
        assert_eq!(e.to_string(), "text_config.head_dim: must be positive");
    }
}
