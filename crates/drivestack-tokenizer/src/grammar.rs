//! The action grammar for constrained decoding: after the prompt a scale token, after a scale token a code token,
//! after 2S tokens the end token. The allowed set at each step is one contiguous id range (or the end id), so
//! it costs O(1) to compute and one pass over the logits to apply.

use crate::error::GrammarError;
use crate::segment::TOKENS_PER_TRAJECTORY;
use crate::vocab::{TokenKind, Vocabulary};
use std::ops::Range;

/// The ids allowed as the next token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Allowed {
    /// A scale token (`<scale_q>`): at even positions of the tail.
    Scales(Range<u32>),
    /// A code token (`<traj_c>`): at odd positions.
    Codes(Range<u32>),
    /// The end token, after 2S action tokens.
    End(u32),
}

impl Allowed {
    pub fn contains(&self, id: u32) -> bool {
        match self {
            Allowed::Scales(r) | Allowed::Codes(r) => r.contains(&id),
            Allowed::End(e) => *e == id,
        }
    }

    /// Sets every disallowed logit to −∞ (ids beyond `logits.len()` are ignored).
    pub fn mask_logits(&self, logits: &mut [f32]) {
        let keep = match self {
            Allowed::Scales(r) | Allowed::Codes(r) => r.clone(),
            Allowed::End(e) => *e..e.saturating_add(1),
        };
        let n = logits.len();
        let (start, end) = ((keep.start as usize).min(n), (keep.end as usize).min(n));
        logits[..start].fill(f32::NEG_INFINITY);
        logits[end..].fill(f32::NEG_INFINITY);
    }
}

/// The grammar over a [`Vocabulary`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grammar {
    vocab: Vocabulary,
}

impl Grammar {
    pub fn new(vocab: Vocabulary) -> Grammar {
        Grammar { vocab }
    }

    pub fn vocabulary(&self) -> &Vocabulary {
        &self.vocab
    }

    /// The allowed next ids after `step` grammatical action tokens (O(1)); `None` once the end token is due
    /// and has been emitted, i.e. for `step > 2S`.
    pub fn allowed_at(&self, step: usize) -> Option<Allowed> {
        match step {
            s if s < TOKENS_PER_TRAJECTORY && s % 2 == 0 => Some(Allowed::Scales(self.vocab.scale_ids())),
            s if s < TOKENS_PER_TRAJECTORY => Some(Allowed::Codes(self.vocab.code_ids())),
            TOKENS_PER_TRAJECTORY => Some(Allowed::End(self.vocab.end_id)),
            _ => None,
        }
    }

    /// The allowed next ids after the tail `prefix` (the ids generated after the prompt), checking that the
    /// prefix itself follows the grammar (O(len ≤ 2S + 1)).
    pub fn allowed(&self, prefix: &[u32]) -> Result<Allowed, GrammarError> {
        let mut state = GrammarState::new(*self);
        for &id in prefix {
            state.push(id)?;
        }
        state.allowed()
    }
}

/// Incremental grammar state for one sequence being decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrammarState {
    grammar: Grammar,
    step: usize,
}

impl GrammarState {
    pub fn new(grammar: Grammar) -> GrammarState {
        GrammarState { grammar, step: 0 }
    }

    /// Tokens accepted so far (the end token included once emitted).
    pub fn step(&self) -> usize {
        self.step
    }

    /// Whether the end token has been accepted.
    pub fn is_finished(&self) -> bool {
        self.step > TOKENS_PER_TRAJECTORY
    }

    /// The allowed next ids.
    pub fn allowed(&self) -> Result<Allowed, GrammarError> {
        self.grammar.allowed_at(self.step).ok_or(GrammarError::Finished(TOKENS_PER_TRAJECTORY))
    }

    /// Accepts `id` if the grammar allows it here.
    pub fn push(&mut self, id: u32) -> Result<(), GrammarError> {
        let ok = match (self.grammar.allowed_at(self.step), self.grammar.vocab.kind(id)) {
            (None, _) => return Err(GrammarError::Finished(TOKENS_PER_TRAJECTORY)),
            (Some(Allowed::Scales(_)), TokenKind::Scale(_)) => true,
            (Some(Allowed::Codes(_)), TokenKind::Code(_)) => true,
            (Some(Allowed::End(_)), TokenKind::End) => true,
            _ => false,
        };
        if !ok {
            return Err(GrammarError::Unexpected { slot: self.step, id });
        }
        self.step += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const V: Vocabulary = Vocabulary { base: 10, end_id: 3, scales: 2, codes: 3 };

    #[test]
    fn scale_code_alternate_then_end() {
        let g = Grammar::new(V);
        assert_eq!(g.allowed(&[]), Ok(Allowed::Scales(10..12)));
        assert_eq!(g.allowed(&[11]), Ok(Allowed::Codes(12..15)));
        assert_eq!(g.allowed(&[11, 14]), Ok(Allowed::Scales(10..12)));
        let full = [10, 12, 11, 13, 10, 14, 11, 12];
        assert_eq!(g.allowed(&full), Ok(Allowed::End(3)));
        let mut done = full.to_vec();
        done.push(3);
        assert_eq!(g.allowed(&done), Err(GrammarError::Finished(8)));
        assert_eq!(g.allowed(&[12]), Err(GrammarError::Unexpected { slot: 0, id: 12 }));
        assert_eq!(g.allowed(&[10, 3]), Err(GrammarError::Unexpected { slot: 1, id: 3 }));
        assert_eq!(g.allowed(&full[..7]).map(|a| a.contains(12)), Ok(true));
    }

    #[test]
    fn masking_keeps_only_the_allowed_range() {
        let g = Grammar::new(V);
        let mut logits = vec![1.0f32; 16];
        g.allowed_at(1).expect("codes").mask_logits(&mut logits);
        let kept: Vec<usize> = (0..16).filter(|&i| logits[i].is_finite()).collect();
        assert_eq!(kept, vec![12, 13, 14]);
        let mut logits = vec![0.5f32; 16];
        g.allowed_at(8).expect("end").mask_logits(&mut logits);
        let kept: Vec<usize> = (0..16).filter(|&i| logits[i].is_finite()).collect();
        assert_eq!(kept, vec![3]);
        // A logits vector shorter than the extended vocabulary masks what it has.
        let mut short = vec![0.0f32; 11];
        g.allowed_at(0).expect("scales").mask_logits(&mut short);
        assert!(short[10].is_finite() && short[..10].iter().all(|x| x.is_infinite()));
    }
}
