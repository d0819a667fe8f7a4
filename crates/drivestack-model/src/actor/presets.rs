//! The actor presets, in one place:
//!
//! * `tiny` — tests: the `tiny` Qwen3-VL shape (D 64, 3 layers), an 8×8 BEV over ±32 m from 3 cameras, a
//!   trained 160-id tokenizer, 8 scales × 32 codes (the preset's tokenizer has the action tokens added).
//! * `small` — the CPU demo: D 256, 4 layers, a 2-block vision tower, a 16×16 BEV (4 m cells) from 4 cameras, a
//!   trained 512-id tokenizer, the tokenizer crate's default 64 scales × 256 codes, and the ego state as one
//!   learned embedding token ([`EgoEncoding::Embedding`]; the other presets write it as text).
//! * `paper` — Qwen3-VL-4B + ResNet-50/FPN BEVFormer (64×64 BEV over ±32 m, 8 NAVSIM cameras, 256-d, 8 heads,
//!   4 anchors × 2 points), the Qwen tokenizer with the action tokens appended. Never allocated in tests: the
//!   weights come from a Hugging Face checkpoint ([`Actor::from_pretrained`](super::Actor::from_pretrained)).

use drivestack_scene::CameraName;
use drivestack_tokenizer::vocab::Vocabulary;

use super::bev::{BackboneConfig, BevConfig};
use super::config::{ActorConfig, BevMode};
use super::prompt::{add_action_tokens, train_tokenizer, EgoEncoding, SpecialIds};
use crate::config::Qwen3VlConfig;
use crate::error::{ModelError, Result};
use crate::tokenizer::TextTokenizer;

/// The preset names.
pub const PRESETS: [&str; 3] = ["tiny", "small", "paper"];

/// A preset: the configuration, and for from-scratch presets the trained tokenizer and its marker ids.
pub struct ActorPreset {
    /// The configuration.
    pub config: ActorConfig,
    /// The tokenizer (from-scratch presets); the `paper` preset uses the checkpoint's `tokenizer.json`.
    pub tokenizer: Option<TextTokenizer>,
    /// Marker ids (for `paper`: the Qwen3-VL ids).
    pub special: SpecialIds,
}

/// The Qwen3-VL marker ids.
pub fn qwen_special_ids() -> SpecialIds {
    SpecialIds {
        im_start: 151_644,
        im_end: 151_645,
        vision_start: 151_652,
        vision_end: 151_653,
        image_pad: 151_655,
        ego: 151_643,
    }
}

fn from_scratch(
    mut vlm: Qwen3VlConfig,
    bev: BevConfig,
    tokenizer_size: usize,
    scales: u32,
    codes: u32,
    front_size: (u32, u32),
    bev_cameras: Vec<CameraName>,
) -> Result<ActorPreset> {
    let tokenizer = train_tokenizer(tokenizer_size)?;
    let special = SpecialIds::from_tokenizer(&tokenizer)?;
    let vocab = Vocabulary { base: tokenizer.vocab_size() as u32, end_id: special.im_end, scales, codes };
    vlm.text.vocab_size = vocab.len() as usize;
    vlm.image_token_id = special.image_pad;
    vlm.video_token_id = tokenizer.token_id("<|video_pad|>").unwrap_or(special.image_pad);
    vlm.vision_start_token_id = special.vision_start;
    vlm.vision_end_token_id = special.vision_end;
    vlm.text.bos_token_id = Some(special.im_start);
    vlm.text.eos_token_id = Some(special.im_end);
    let tokenizer = add_action_tokens(&tokenizer, &vocab)?;
    let config = ActorConfig {
        vlm,
        bev,
        vocab,
        mode: BevMode::DeepStack,
        ego: EgoEncoding::Text,
        front_size,
        bev_cameras,
        bev_semantic: None,
    };
    config.validate()?;
    Ok(ActorPreset { config, tokenizer: Some(tokenizer), special })
}

/// A named preset ([`PRESETS`]).
pub fn preset(name: &str) -> Result<ActorPreset> {
    let unknown = || ModelError::Input(format!("unknown actor preset `{name}` (known: {})", PRESETS.join(", ")));
    match name {
        "tiny" => {
            let vlm = Qwen3VlConfig::preset("tiny").ok_or_else(unknown)?;
            let bev = BevConfig {
                backbone: BackboneConfig {
                    blocks: vec![1, 1],
                    stem_width: 8,
                    base_width: 4,
                    expansion: 2,
                    out_stages: vec![1],
                    fpn_width: 32,
                },
                bev_h: 8,
                bev_w: 8,
                range_m: 32.0,
                z_range: [-2.0, 6.0],
                anchors: 4,
                heads: 2,
                sca_points: 4,
                tsa_points: 2,
                ffn_dim: 64,
                image_size: (64, 32),
                cameras: 3,
            };
            from_scratch(vlm, bev, 160, 8, 32, (128, 64), vec![CameraName::L0, CameraName::F0, CameraName::R0])
        }
        "small" => {
            let mut vlm = Qwen3VlConfig::preset("small").ok_or_else(unknown)?;
            let t = &mut vlm.text;
            t.hidden_size = 256;
            t.num_hidden_layers = 4;
            t.num_attention_heads = 4;
            t.num_key_value_heads = 2;
            t.head_dim = 64;
            t.intermediate_size = 768;
            t.mrope_section = [12, 10, 10];
            let v = &mut vlm.vision;
            v.depth = 2;
            v.hidden_size = 128;
            v.num_heads = 2;
            v.intermediate_size = 256;
            v.num_position_embeddings = 256;
            v.out_hidden_size = 256;
            v.deepstack_visual_indexes = vec![0, 1];
            let bev = BevConfig {
                backbone: BackboneConfig {
                    blocks: vec![1, 1, 1],
                    stem_width: 16,
                    base_width: 8,
                    expansion: 4,
                    out_stages: vec![1, 2],
                    fpn_width: 64,
                },
                bev_h: 16,
                bev_w: 16,
                range_m: 32.0,
                z_range: [-2.0, 6.0],
                anchors: 4,
                heads: 4,
                sca_points: 8,
                tsa_points: 4,
                ffn_dim: 128,
                image_size: (192, 96),
                cameras: 4,
            };
            let cams = vec![CameraName::L0, CameraName::F0, CameraName::R0, CameraName::B0];
            let mut small = from_scratch(vlm, bev, 512, 64, 256, (256, 128), cams)?;
            // A from-scratch decoder learns the ego state from one embedded token much sooner than from digit
            // tokens (the trained tokenizer splits `5.3` into three): after the same 650 SFT steps of the
            // first SFT recipe (the example that `drivestack-train` replaced), held-out ADE / FDE 0.64 / 1.30 m against 1.02 / 2.37 m with the
            // text form (EPDMS 0.742 against 0.710; both while a tied head still drifted from the embedding).
            small.config.ego = EgoEncoding::Embedding;
            Ok(small)
        }
        "paper" => {
            let mut vlm = Qwen3VlConfig::preset("qwen3-vl-4b").ok_or_else(unknown)?;
            let vocab = Vocabulary::qwen3_vl(64, 256);
            vlm.text.vocab_size = vlm.text.vocab_size.max(vocab.len() as usize);
            let bev = BevConfig {
                backbone: BackboneConfig {
                    blocks: vec![3, 4, 6, 3],
                    stem_width: 64,
                    base_width: 64,
                    expansion: 4,
                    out_stages: vec![1, 2, 3],
                    fpn_width: 256,
                },
                bev_h: 64,
                bev_w: 64,
                range_m: 32.0,
                z_range: [-2.0, 6.0],
                anchors: 4,
                heads: 8,
                sca_points: 8,
                tsa_points: 4,
                ffn_dim: 512,
                image_size: (960, 544),
                cameras: 8,
            };
            let config = ActorConfig {
                vlm,
                bev,
                vocab,
                mode: BevMode::DeepStack,
                ego: EgoEncoding::Text,
                front_size: (832, 448),
                bev_cameras: CameraName::ALL.to_vec(),
                bev_semantic: None,
            };
            config.validate()?;
            Ok(ActorPreset { config, tokenizer: None, special: qwen_special_ids() })
        }
        _ => Err(unknown()),
    }
}
