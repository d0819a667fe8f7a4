//! The actor's input sequence: instruction text with the driving command, the ego state (as text, or one learned
//! embedding token), the front-camera image tokens, the BEV placeholder tokens (an image-like run whose 3-D
//! MRoPE positions follow the merged BEV grid), then the 2S-token action tail and its end token.
//!
//! Layout (Qwen chat template; the trained tokenizer of the from-scratch presets knows the same markers):
//! `<|im_start|>user\nCommand: {cmd}. {ego}\nFront camera: <|vision_start|>{cam × N_c}<|vision_end|>\n`
//! `BEV: <|vision_start|>{bev × N_b}<|vision_end|>\nPlan the next {S} seconds.<|im_end|>\n<|im_start|>assistant\n`
//! `{a_1 … a_2S}{end}` — the BEV line is absent when the actor has no BEV tokens.

use std::ops::Range;

use drivestack_scene::{DrivingCommand, Pose2, Scene};
use drivestack_tokenizer::vocab::Vocabulary;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use crate::positions::{IMAGE, TEXT};
use crate::tokenizer::TextTokenizer;

/// Past ego poses the prompt carries (current frame included).
pub const HISTORY_FRAMES: usize = 4;

/// Special markers the prompt uses, in the order the trained tokenizer gives them ids.
pub const SPECIAL_TOKENS: [&str; 8] = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
    "<|ego_state|>",
];

/// How the ego state enters the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EgoEncoding {
    /// As text: speed, acceleration and the 4-frame pose history with one decimal (the default: it needs no new
    /// parameters, so a pretrained checkpoint reads it from the first step).
    Text,
    /// As one `<|ego_state|>` token whose embedding an MLP computes from the same numbers.
    Embedding,
}

/// The ego state of one observation, in the current ego frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoState {
    /// Speed along the body x axis, m/s.
    pub speed: f64,
    /// Body-frame acceleration `(ax, ay)`, m/s².
    pub acceleration: [f64; 2],
    /// Poses `(x, y, heading)` of the last [`HISTORY_FRAMES`] frames (oldest first, the current one last, which is
    /// the origin), in the current ego frame.
    pub history: [[f64; 3]; HISTORY_FRAMES],
}

impl EgoState {
    /// The ego state of `scene`'s current frame (missing history frames repeat the oldest available one).
    pub fn from_scene(scene: &Scene) -> Self {
        let cur_i = scene.current_index();
        let cur = &scene.frames[cur_i].ego;
        let mut history = [[0.0; 3]; HISTORY_FRAMES];
        for (k, slot) in history.iter_mut().enumerate() {
            let i = (cur_i + k + 1).saturating_sub(HISTORY_FRAMES);
            let p: Pose2 = cur.pose.relative(scene.frames[i].ego.pose);
            *slot = [p.x, p.y, p.heading];
        }
        EgoState { speed: cur.velocity.x, acceleration: [cur.acceleration.x, cur.acceleration.y], history }
    }

    /// The numbers the ego embedding reads: speed, acceleration, then the history poses (15 values).
    pub fn features(&self) -> Vec<f32> {
        let mut v = vec![self.speed as f32 / 10.0, self.acceleration[0] as f32, self.acceleration[1] as f32];
        for p in &self.history {
            v.extend([p[0] as f32 / 10.0, p[1] as f32 / 10.0, p[2] as f32]);
        }
        v
    }

    /// The ego state as prompt text.
    pub fn text(&self) -> String {
        let hist: Vec<String> = self.history.iter().map(|p| format!("{:.1} {:.1} {:.1}", p[0], p[1], p[2])).collect();
        format!(
            "Speed {:.1} m/s, acceleration {:.1} {:.1} m/s2. History: {}.",
            self.speed,
            self.acceleration[0],
            self.acceleration[1],
            hist.join("; ")
        )
    }
}

/// Number of features [`EgoState::features`] gives.
pub const EGO_FEATURES: usize = 3 + 3 * HISTORY_FRAMES;

/// Ids of the markers in the model's vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpecialIds {
    /// `<|im_start|>`.
    pub im_start: u32,
    /// `<|im_end|>`.
    pub im_end: u32,
    /// `<|vision_start|>`.
    pub vision_start: u32,
    /// `<|vision_end|>`.
    pub vision_end: u32,
    /// `<|image_pad|>` (camera and BEV placeholders).
    pub image_pad: u32,
    /// `<|ego_state|>` (the ego embedding's placeholder; any id works, its embedding is replaced).
    pub ego: u32,
}

impl SpecialIds {
    /// Looks the markers up in `tokenizer`; the ego marker falls back to `<|endoftext|>` (Qwen has no such token and
    /// its row is replaced anyway).
    pub fn from_tokenizer(t: &TextTokenizer) -> Result<Self> {
        let one = |s: &str| -> Result<u32> {
            t.token_id(s).ok_or_else(|| ModelError::Tokenizer(format!("`{s}` is not a token")))
        };
        let ego = one("<|ego_state|>").or_else(|_| one("<|endoftext|>"))?;
        Ok(SpecialIds {
            im_start: one("<|im_start|>")?,
            im_end: one("<|im_end|>")?,
            vision_start: one("<|vision_start|>")?,
            vision_end: one("<|vision_end|>")?,
            image_pad: one("<|image_pad|>")?,
            ego,
        })
    }
}

/// The token layout of one prompt (every row of a batch shares it).
#[derive(Debug, Clone, PartialEq)]
pub struct PromptLayout {
    /// Token ids.
    pub ids: Vec<u32>,
    /// Modality per token for MRoPE ([`TEXT`] / [`IMAGE`]).
    pub types: Vec<u8>,
    /// `(t, h, w)` grids of the image-like runs in order: the camera's patch grid, then the BEV grid (in cells,
    /// merged 2×2 like patches).
    pub grids: Vec<[usize; 3]>,
    /// Positions of the camera tokens.
    pub camera: Range<usize>,
    /// Positions of the BEV tokens (empty without BEV tokens).
    pub bev: Range<usize>,
    /// Position of the ego embedding token, in [`EgoEncoding::Embedding`].
    pub ego: Option<usize>,
    /// Positions of the action tail (2S tokens, then the end token), when the tail is part of the sequence;
    /// otherwise the empty range at the end of the prompt.
    pub tail: Range<usize>,
    /// Where padding goes when prompts of different lengths share a batch: right after the last text of variable
    /// length (the ego text, or the command text with the ego embedding), so every range after it lines up.
    pub pad_at: usize,
    /// Masked padding tokens inserted at `pad_at` ([`PromptLayout::pad`]); empty when none.
    pub padding: Range<usize>,
}

impl PromptLayout {
    /// Positions of the environment tokens (camera, then BEV) — what the critic reads.
    pub fn env_positions(&self) -> Vec<usize> {
        self.camera.clone().chain(self.bev.clone()).collect()
    }

    /// Length of the prompt before the action tail.
    pub fn prefix_len(&self) -> usize {
        self.tail.start
    }

    /// Inserts `n` padding tokens (`id`, text type) at [`PromptLayout::pad_at`] and shifts every range behind
    /// them: the prompt of a batch row whose variable text is `n` tokens shorter than the longest. The padding
    /// is masked out of attention and skipped by the positions ([`PromptLayout::attention_mask`]), so the padded
    /// row computes what the unpadded one does; any id works.
    pub fn pad(&mut self, n: usize, id: u32) {
        if n == 0 {
            return;
        }
        let at = self.pad_at;
        self.ids.splice(at..at, std::iter::repeat_n(id, n));
        self.types.splice(at..at, std::iter::repeat_n(TEXT, n));
        let shift = |r: &Range<usize>| if r.start >= at { r.start + n..r.end + n } else { r.clone() };
        self.camera = shift(&self.camera);
        self.bev = shift(&self.bev);
        self.tail = shift(&self.tail);
        self.ego = self.ego.map(|e| if e >= at { e + n } else { e });
        self.padding = if self.padding.is_empty() { at..at + n } else { self.padding.start..self.padding.end + n };
    }

    /// The attention mask of the prompt: 1 for real tokens, 0 for padding.
    pub fn attention_mask(&self) -> Vec<i64> {
        (0..self.ids.len()).map(|i| i64::from(!self.padding.contains(&i))).collect()
    }
}

/// Everything the text part of a prompt needs.
#[derive(Debug, Clone, PartialEq)]
pub struct PromptSpec {
    /// The driving command.
    pub command: DrivingCommand,
    /// The ego state.
    pub ego: EgoState,
    /// Ego encoding.
    pub ego_encoding: EgoEncoding,
    /// Camera patch grid `(t, h, w)`.
    pub camera_grid: [usize; 3],
    /// BEV cell grid `(1, H, W)`, or `None` without BEV tokens.
    pub bev_grid: Option<[usize; 3]>,
    /// Spatial merge size (2).
    pub merge: usize,
}

/// The instruction line of a command.
pub fn command_text(c: DrivingCommand) -> &'static str {
    match c {
        DrivingCommand::Left => "turn left",
        DrivingCommand::Straight => "go straight",
        DrivingCommand::Right => "turn right",
        DrivingCommand::Unknown => "follow the route",
    }
}

/// Builds the layout; `tail` (2S action ids; the end id is appended) is included for teacher forcing.
pub fn build_prompt(
    tok: &TextTokenizer,
    ids: &SpecialIds,
    spec: &PromptSpec,
    tail: Option<&[u32]>,
    vocab: &Vocabulary,
) -> Result<PromptLayout> {
    let mut out = PromptLayout {
        ids: Vec::new(),
        types: Vec::new(),
        grids: Vec::new(),
        camera: 0..0,
        bev: 0..0,
        ego: None,
        tail: 0..0,
        pad_at: 0,
        padding: 0..0,
    };
    let text = |out: &mut PromptLayout, s: &str| -> Result<()> {
        let t = tok.encode(s)?;
        out.types.extend(std::iter::repeat_n(TEXT, t.len()));
        out.ids.extend(t);
        Ok(())
    };
    let special = |out: &mut PromptLayout, id: u32| {
        out.ids.push(id);
        out.types.push(TEXT);
    };
    let image = |out: &mut PromptLayout, grid: [usize; 3]| -> Result<Range<usize>> {
        let m2 = spec.merge * spec.merge;
        if !grid[1].is_multiple_of(spec.merge) || !grid[2].is_multiple_of(spec.merge) {
            return Err(ModelError::Input(format!("grid {grid:?} is not divisible by the merge size {}", spec.merge)));
        }
        let n = grid[0] * grid[1] * grid[2] / m2;
        out.ids.push(ids.vision_start);
        out.types.push(TEXT);
        let start = out.ids.len();
        out.ids.extend(std::iter::repeat_n(ids.image_pad, n));
        out.types.extend(std::iter::repeat_n(IMAGE, n));
        out.ids.push(ids.vision_end);
        out.types.push(TEXT);
        out.grids.push(grid);
        Ok(start..start + n)
    };
    special(&mut out, ids.im_start);
    text(&mut out, &format!("user\nCommand: {}. ", command_text(spec.command)))?;
    out.pad_at = out.ids.len();
    match spec.ego_encoding {
        EgoEncoding::Text => {
            text(&mut out, &spec.ego.text())?;
            out.pad_at = out.ids.len();
        }
        EgoEncoding::Embedding => {
            text(&mut out, "Ego state: ")?;
            out.ego = Some(out.ids.len());
            special(&mut out, ids.ego);
        }
    }
    text(&mut out, "\nFront camera: ")?;
    out.camera = image(&mut out, spec.camera_grid)?;
    if let Some(g) = spec.bev_grid {
        text(&mut out, "\nBEV: ")?;
        out.bev = image(&mut out, g)?;
    }
    text(&mut out, &format!("\nPlan the next {} seconds.", drivestack_tokenizer::segment::SEGMENTS))?;
    special(&mut out, ids.im_end);
    text(&mut out, "\n")?;
    special(&mut out, ids.im_start);
    text(&mut out, "assistant\n")?;
    let start = out.ids.len();
    out.tail = start..start;
    if let Some(t) = tail {
        if t.len() != 2 * drivestack_tokenizer::segment::SEGMENTS {
            return Err(ModelError::Input(format!(
                "an action tail has {} ids, not {}",
                t.len(),
                2 * drivestack_tokenizer::segment::SEGMENTS
            )));
        }
        if let Some(bad) = t.iter().find(|&&id| !vocab.action_ids().contains(&id)) {
            return Err(ModelError::Input(format!("id {bad} in the action tail is not an action token")));
        }
        out.ids.extend_from_slice(t);
        out.ids.push(vocab.end_id);
        out.types.extend(std::iter::repeat_n(TEXT, t.len() + 1));
        out.tail = start..out.ids.len();
    }
    Ok(out)
}

/// Example prompt texts for training a from-scratch tokenizer: every command and a sweep of ego states, so the
/// learned merges cover the template words and the number formats.
pub fn tokenizer_corpus() -> Vec<String> {
    let mut out = Vec::new();
    for (k, c) in DrivingCommand::ALL.iter().enumerate() {
        for i in 0..60 {
            let f = i as f64;
            let ego = EgoState {
                speed: (f * 0.37 + k as f64) % 20.0,
                acceleration: [((f * 0.53) % 6.0) - 3.0, ((f * 0.29) % 2.0) - 1.0],
                history: std::array::from_fn(|j| {
                    let back = (HISTORY_FRAMES - 1 - j) as f64;
                    [-back * (f * 0.21 % 5.0), back * ((f * 0.11) % 1.0 - 0.5), ((f * 0.07) % 0.6) - 0.3]
                }),
            };
            out.push(format!(
                "user\nCommand: {}. {}\nFront camera: \nBEV: \nPlan the next {} seconds.\nassistant\nEgo state: ",
                command_text(*c),
                ego.text(),
                drivestack_tokenizer::segment::SEGMENTS
            ));
        }
    }
    // Every printable ASCII character, so nothing the template can produce is unknown.
    out.push((32u8..127).map(char::from).collect());
    out
}

/// Trains a byte-pair-encoding tokenizer of at most `vocab_size` ids on [`tokenizer_corpus`], with
/// [`SPECIAL_TOKENS`] first (ids 0..8). Deterministic: the same size gives the same tokenizer.
pub fn train_tokenizer(vocab_size: usize) -> Result<TextTokenizer> {
    use tokenizers::models::bpe::{BpeTrainerBuilder, BPE};
    use tokenizers::models::TrainerWrapper;
    use tokenizers::pre_tokenizers::whitespace::Whitespace;
    use tokenizers::{AddedToken, Tokenizer};
    let err = |e: tokenizers::Error| ModelError::Tokenizer(e.to_string());
    let specials: Vec<AddedToken> = SPECIAL_TOKENS.iter().map(|s| AddedToken::from(*s, true)).collect();
    let trainer = BpeTrainerBuilder::new()
        .vocab_size(vocab_size)
        .min_frequency(2)
        .show_progress(false)
        .special_tokens(specials.clone())
        .build();
    let mut trainer = TrainerWrapper::BpeTrainer(trainer);
    let mut tk = Tokenizer::new(BPE::default());
    tk.with_pre_tokenizer(Some(Whitespace {}));
    tk.train(&mut trainer, tokenizer_corpus().into_iter()).map_err(err)?;
    tk.add_special_tokens(&specials);
    let json = tk.to_string(false).map_err(err)?;
    TextTokenizer::from_json_bytes(json.as_bytes())
}

/// The tokenizer with the action tokens of `vocab` added (`<scale_q>` then `<traj_c>`), checked to land on the
/// layout's ids: what the Qwen tokenizer of a checkpoint (or a trained one) needs to read and write action tails.
pub fn add_action_tokens(tok: &TextTokenizer, vocab: &Vocabulary) -> Result<TextTokenizer> {
    if tok.vocab_size() != vocab.base as usize {
        return Err(ModelError::Tokenizer(format!(
            "the tokenizer has {} ids but the action layout starts at {}",
            tok.vocab_size(),
            vocab.base
        )));
    }
    let out = tok.with_added_tokens(&vocab.added_tokens());
    for id in [vocab.scale_id(0), vocab.code_id(0), vocab.len() - 1] {
        let s = vocab.token_string(id).ok_or_else(|| ModelError::Tokenizer(format!("id {id} is no action")))?;
        if out.token_id(&s) != Some(id) {
            return Err(ModelError::Tokenizer(format!("`{s}` got id {:?}, not {id}", out.token_id(&s))));
        }
    }
    Ok(out)
}
