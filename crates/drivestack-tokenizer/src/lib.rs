//! # drivestack-tokenizer
//!
//! The action tokenizer of DriveStack-VLA (paper §3.1.3): a NAVSIM trajectory (8 ego-local poses at 0.5 s) is
//! S = 4 segments of 1 s, each written as one scale token ⟨scale_q⟩ and one code token ⟨traj_c⟩ and decoded by a
//! frozen codebook.
//!
//! - [`segment`]: cutting trajectories into segments in their start pose's frame and composing them back;
//! - [`codebook`]: the frozen codebook (scale levels × normalized shapes), closed-loop beam-search encoding,
//!   decoding;
//! - [`fit`]: deterministic fitting (k-means or K-disk shapes; log, linear or quantile scale levels);
//! - [`storage`]: the on-disk form (safetensors + JSON metadata with a format version, atomic writes);
//! - [`vocab`]: the one mapping between token ids and (scale, code) indices, appended after a base vocabulary;
//! - [`reward`]: the stage-2 format reward (supplementary eqs. S3–S6);
//! - [`grammar`]: the allowed next ids for constrained decoding;
//! - [`eval`]: reconstruction ADE / FDE.
//!
//! [`ActionTokenizer`] ties a codebook to its vocabulary: trajectory ↔ token ids.

pub mod codebook;
pub mod data;
pub mod error;
pub mod eval;
pub mod fit;
pub mod grammar;
pub mod reward;
pub mod segment;
pub mod storage;
pub mod vocab;

pub use codebook::Codebook;
pub use error::{
    CodebookError, DecodeError, FitError, GrammarError, ParseChoiceError, TrajectoryError, VocabularyError,
};
pub use fit::{fit, FitConfig, FitReport, ScaleBinning, ShapeDesign};
pub use grammar::{Allowed, Grammar, GrammarState};
pub use reward::{format_reward, FormatReward, FormatRewardWeights, ALPHA_FMT};
pub use segment::{Segment, Shape, SEGMENTS, TOKENS_PER_TRAJECTORY};
pub use storage::{load, save, StoredCodebook};
pub use vocab::{action_tail, ActionTokens, SegmentToken, TokenKind, Vocabulary};

use drivestack_scene::Trajectory;
use std::path::Path;

/// A codebook with its token layout: trajectories to token ids and back, the format reward and the grammar.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionTokenizer {
    codebook: Codebook,
    vocab: Vocabulary,
}

impl ActionTokenizer {
    /// Ties `codebook` to a layout after `base` ids ended by `end_id`.
    pub fn new(codebook: Codebook, base: u32, end_id: u32) -> Result<ActionTokenizer, CodebookError> {
        let vocab =
            Vocabulary { base, end_id, scales: codebook.num_scales() as u32, codes: codebook.num_codes() as u32 };
        vocab.validate().map_err(CodebookError::Vocabulary)?;
        Ok(ActionTokenizer { codebook, vocab })
    }

    /// Loads a codebook directory with the layout recorded in it.
    pub fn load(dir: impl AsRef<Path>) -> Result<ActionTokenizer, CodebookError> {
        let s = storage::load(dir)?;
        Ok(ActionTokenizer { codebook: s.codebook, vocab: s.vocabulary })
    }

    pub fn codebook(&self) -> &Codebook {
        &self.codebook
    }

    pub fn vocabulary(&self) -> &Vocabulary {
        &self.vocab
    }

    pub fn grammar(&self) -> Grammar {
        Grammar::new(self.vocab)
    }

    /// The 2S token ids of a trajectory (no end token).
    pub fn encode(&self, traj: &Trajectory) -> Result<[u32; TOKENS_PER_TRAJECTORY], TrajectoryError> {
        Ok(self.vocab.to_ids(&self.codebook.encode(traj)?))
    }

    /// Decodes an action tail (the ids before the end token) or says why it is not decodable.
    pub fn decode(&self, tail: &[u32]) -> Result<Trajectory, DecodeError> {
        self.codebook.decode(&self.vocab.from_ids(tail)?)
    }

    /// The format reward of an action tail with the paper's weights.
    pub fn format_reward(&self, tail: &[u32]) -> FormatReward {
        reward::format_reward(&self.vocab, tail, &FormatRewardWeights::default())
    }
}
