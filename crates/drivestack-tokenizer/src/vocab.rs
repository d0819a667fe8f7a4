//! The action vocabulary: where ⟨scale_q⟩ and ⟨traj_c⟩ tokens sit among a language model's token ids. This is
//! the one place that maps between token ids and (scale, code) indices.
//!
//! Layout: the action ids are appended after a base vocabulary of `base` ids (a Qwen tokenizer's length), scales
//! first, then codes: `<scale_q>` = `base + q`, `<traj_c>` = `base + N + c`. Extending the Qwen tokenizer with
//! [`Vocabulary::added_tokens`] in order gives exactly these ids. The end token (`<|im_end|>` for Qwen) is a
//! base-vocabulary id that closes the action tail.

use crate::error::{DecodeError, VocabularyError};
use crate::segment::{SEGMENTS, TOKENS_PER_TRAJECTORY};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Length of the Qwen3-VL tokenizer (151,643 byte-level BPE tokens and 26 added special tokens): the first id
/// free for action tokens.
pub const QWEN3_VL_BASE_VOCAB: u32 = 151_669;
/// `<|im_end|>` of the Qwen3-VL tokenizer: the end of an assistant turn, which closes the action tail.
pub const QWEN3_VL_IM_END: u32 = 151_645;

/// One segment's pair of indices: the scale level `q` and the shape code `c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SegmentToken {
    pub scale: u32,
    pub code: u32,
}

/// A whole trajectory as tokens: one (scale, code) pair per segment.
pub type ActionTokens = [SegmentToken; SEGMENTS];

/// What an id is in the extended vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TokenKind {
    /// `<scale_q>`.
    Scale(u32),
    /// `<traj_c>`.
    Code(u32),
    /// The end token.
    End,
    /// Any other id (text, special tokens, or beyond the extended vocabulary).
    Other,
}

/// The id layout of the action tokens; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Vocabulary {
    /// First action id (the base vocabulary's length).
    pub base: u32,
    /// Id of the end token (inside the base vocabulary).
    pub end_id: u32,
    /// Number of scale tokens (N).
    pub scales: u32,
    /// Number of code tokens (K).
    pub codes: u32,
}

impl Vocabulary {
    /// The layout after the Qwen3-VL tokenizer, ended by `<|im_end|>`.
    pub fn qwen3_vl(scales: u32, codes: u32) -> Vocabulary {
        Vocabulary { base: QWEN3_VL_BASE_VOCAB, end_id: QWEN3_VL_IM_END, scales, codes }
    }

    /// Checks the layout: at least one scale and one code, the end id inside the base vocabulary, no overflow.
    pub fn validate(&self) -> Result<(), VocabularyError> {
        let Vocabulary { base, end_id, scales, codes } = *self;
        if scales == 0 || codes == 0 {
            return Err(VocabularyError::NoActionTokens { scales, codes });
        }
        if end_id >= base {
            return Err(VocabularyError::EndOutsideBase { end_id, base });
        }
        if base.checked_add(scales).and_then(|v| v.checked_add(codes)).is_none() {
            return Err(VocabularyError::Overflow { base, scales, codes });
        }
        Ok(())
    }

    /// Size of the extended vocabulary (base + N + K).
    pub fn len(&self) -> u32 {
        self.base + self.scales + self.codes
    }

    /// Whether the layout has no action token.
    pub fn is_empty(&self) -> bool {
        self.scales == 0 && self.codes == 0
    }

    /// Ids of the scale tokens.
    pub fn scale_ids(&self) -> Range<u32> {
        self.base..self.base + self.scales
    }

    /// Ids of the code tokens.
    pub fn code_ids(&self) -> Range<u32> {
        self.base + self.scales..self.len()
    }

    /// Ids of all action tokens (V_act = V_scale ∪ V_traj).
    pub fn action_ids(&self) -> Range<u32> {
        self.base..self.len()
    }

    pub fn scale_id(&self, q: u32) -> u32 {
        self.base + q
    }

    pub fn code_id(&self, c: u32) -> u32 {
        self.base + self.scales + c
    }

    /// What `id` is.
    pub fn kind(&self, id: u32) -> TokenKind {
        if id == self.end_id {
            TokenKind::End
        } else if self.scale_ids().contains(&id) {
            TokenKind::Scale(id - self.base)
        } else if self.code_ids().contains(&id) {
            TokenKind::Code(id - self.base - self.scales)
        } else {
            TokenKind::Other
        }
    }

    /// The token string of an action id (`<scale_q>` or `<traj_c>`).
    pub fn token_string(&self, id: u32) -> Option<String> {
        match self.kind(id) {
            TokenKind::Scale(q) => Some(format!("<scale_{q}>")),
            TokenKind::Code(c) => Some(format!("<traj_{c}>")),
            _ => None,
        }
    }

    /// The id of an action token string; `None` for anything else.
    pub fn parse_token(&self, s: &str) -> Option<u32> {
        let inner = s.strip_prefix('<')?.strip_suffix('>')?;
        let parse = |digits: &str| -> Option<u32> {
            // Canonical decimal only: no sign, no leading zeros, so that strings and ids map one to one.
            let ok = !digits.is_empty()
                && digits.bytes().all(|b| b.is_ascii_digit())
                && (digits == "0" || !digits.starts_with('0'));
            ok.then(|| digits.parse().ok()).flatten()
        };
        if let Some(q) = inner.strip_prefix("scale_").and_then(parse) {
            return (q < self.scales).then(|| self.scale_id(q));
        }
        let c = inner.strip_prefix("traj_").and_then(parse)?;
        (c < self.codes).then(|| self.code_id(c))
    }

    /// The action token strings in id order: append them to the base tokenizer to obtain this layout.
    pub fn added_tokens(&self) -> Vec<String> {
        self.action_ids().filter_map(|id| self.token_string(id)).collect()
    }

    /// The 2S ids of a tokenized trajectory: ⟨scale_q1⟩ ⟨traj_c1⟩ … ⟨scale_qS⟩ ⟨traj_cS⟩ (no end token).
    /// Indices beyond the layout are the caller's error and saturate into the code range's end.
    pub fn to_ids(&self, tokens: &ActionTokens) -> [u32; TOKENS_PER_TRAJECTORY] {
        std::array::from_fn(|j| {
            let t = tokens[j / 2];
            if j % 2 == 0 {
                self.scale_id(t.scale.min(self.scales.saturating_sub(1)))
            } else {
                self.code_id(t.code.min(self.codes.saturating_sub(1)))
            }
        })
    }

    /// Parses an action tail of exactly 2S ids (end token excluded) into (scale, code) pairs, refusing any
    /// deviation from the alternating layout with a typed error.
    pub fn from_ids(&self, ids: &[u32]) -> Result<ActionTokens, DecodeError> {
        if ids.len() != TOKENS_PER_TRAJECTORY {
            return Err(DecodeError::WrongLength { found: ids.len(), expected: TOKENS_PER_TRAJECTORY });
        }
        let mut out = [SegmentToken { scale: 0, code: 0 }; SEGMENTS];
        for (slot, &id) in ids.iter().enumerate() {
            let kind = self.kind(id);
            let seg = &mut out[slot / 2];
            match (slot % 2, kind) {
                (_, TokenKind::End | TokenKind::Other) => return Err(DecodeError::OutOfVocabulary { slot, id }),
                (0, TokenKind::Scale(q)) => seg.scale = q,
                (0, TokenKind::Code(_)) => return Err(DecodeError::ExpectedScale { slot, id }),
                (_, TokenKind::Code(c)) => seg.code = c,
                (_, TokenKind::Scale(_)) => return Err(DecodeError::ExpectedCode { slot, id }),
            }
        }
        Ok(out)
    }
}

/// The action tail of a generated continuation: the ids before the first end token (all of them when no end
/// token was generated). This is the sequence **a**ᵢ that the format reward and the decoder see.
pub fn action_tail(generated: &[u32], end_id: u32) -> &[u32] {
    let n = generated.iter().position(|&id| id == end_id).unwrap_or(generated.len());
    &generated[..n]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab() -> Vocabulary {
        Vocabulary { base: 100, end_id: 7, scales: 4, codes: 10 }
    }

    #[test]
    fn ids_are_appended_after_the_base() {
        let v = vocab();
        assert_eq!(v.scale_ids(), 100..104);
        assert_eq!(v.code_ids(), 104..114);
        assert_eq!(v.len(), 114);
        assert_eq!(v.kind(103), TokenKind::Scale(3));
        assert_eq!(v.kind(104), TokenKind::Code(0));
        assert_eq!(v.kind(114), TokenKind::Other);
        assert_eq!(v.kind(99), TokenKind::Other);
        assert_eq!(v.kind(7), TokenKind::End);
        let added = v.added_tokens();
        assert_eq!(added.len(), 14);
        assert_eq!(added[0], "<scale_0>");
        assert_eq!(added[4], "<traj_0>");
        for (i, s) in added.iter().enumerate() {
            assert_eq!(v.parse_token(s), Some(100 + i as u32));
        }
        assert_eq!(v.parse_token("<scale_4>"), None);
        assert_eq!(v.parse_token("<traj_01>"), None);
        assert_eq!(v.parse_token("<traj_+1>"), None);
        assert_eq!(v.parse_token("scale_1"), None);
    }

    #[test]
    fn from_ids_types_its_errors() {
        let v = vocab();
        let ok = [100, 104, 101, 105, 102, 106, 103, 113];
        let t = v.from_ids(&ok).expect("valid");
        assert_eq!(t[3], SegmentToken { scale: 3, code: 9 });
        assert_eq!(v.to_ids(&t), ok);
        assert_eq!(v.from_ids(&ok[..7]), Err(DecodeError::WrongLength { found: 7, expected: 8 }));
        let mut bad = ok;
        bad[2] = 104;
        assert_eq!(v.from_ids(&bad), Err(DecodeError::ExpectedScale { slot: 2, id: 104 }));
        bad = ok;
        bad[5] = 101;
        assert_eq!(v.from_ids(&bad), Err(DecodeError::ExpectedCode { slot: 5, id: 101 }));
        bad = ok;
        bad[1] = 7;
        assert_eq!(v.from_ids(&bad), Err(DecodeError::OutOfVocabulary { slot: 1, id: 7 }));
        bad = ok;
        bad[6] = 114;
        assert_eq!(v.from_ids(&bad), Err(DecodeError::OutOfVocabulary { slot: 6, id: 114 }));
    }

    #[test]
    fn action_tail_stops_at_the_end_token() {
        assert_eq!(action_tail(&[1, 2, 7, 3], 7), &[1, 2]);
        assert_eq!(action_tail(&[1, 2], 7), &[1, 2]);
        assert!(action_tail(&[7], 7).is_empty());
    }

    #[test]
    fn layout_validation() {
        assert!(vocab().validate().is_ok());
        let outside = Vocabulary { end_id: 100, ..vocab() }.validate().unwrap_err();
        assert_eq!(outside, VocabularyError::EndOutsideBase { end_id: 100, base: 100 });
        assert_eq!(outside.to_string(), "end id 100 is not inside the base vocabulary of 100 ids");
        let empty = Vocabulary { codes: 0, ..vocab() }.validate().unwrap_err();
        assert_eq!(empty.to_string(), "vocabulary needs scales and codes (has 4 and 0)");
        let huge = Vocabulary { base: u32::MAX - 1, end_id: 0, scales: 1, codes: 1 }.validate().unwrap_err();
        assert!(matches!(huge, VocabularyError::Overflow { .. }), "{huge}");
        assert!(Vocabulary::qwen3_vl(64, 512).validate().is_ok());
    }
}
