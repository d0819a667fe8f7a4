//! The inference gate of the critic (paper §3.5, Fig. S1): the score head ranks the candidates; when the best
//! predicted score reaches the threshold δ_s the best candidate is taken as it is, otherwise the candidate whose
//! score is closest to δ_s (with every score below it, the best one) is corrected by the refinement head.

/// What the planner does with its candidates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Choice {
    /// Drive candidate `index` unchanged.
    Take {
        /// The candidate.
        index: usize,
    },
    /// Refine candidate `index`, then drive the refined plan.
    Refine {
        /// The candidate.
        index: usize,
    },
}

impl Choice {
    /// The chosen candidate.
    pub fn index(&self) -> usize {
        match *self {
            Choice::Take { index } | Choice::Refine { index } => index,
        }
    }
}

/// The gate over predicted scores: `None` when there is no candidate. Scores that are not finite never win.
/// With `refine` off a best score below δ_s is still taken unchanged.
pub fn choose(scores: &[f32], delta_s: f32, refine: bool) -> Option<Choice> {
    let key = |s: f32| if s.is_finite() { s } else { f32::NEG_INFINITY };
    let (best, &top) = scores.iter().enumerate().max_by(|a, b| key(*a.1).total_cmp(&key(*b.1)).then(b.0.cmp(&a.0)))?;
    if key(top) >= delta_s || !refine {
        return Some(Choice::Take { index: best });
    }
    // Every finite score is below δ_s here, so the closest to it is the best one; ties go to the first.
    Some(Choice::Refine { index: best })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gate_takes_refines_or_keeps_the_best() {
        // Best score at or above δ_s: taken as it is.
        assert_eq!(choose(&[0.2, 0.9, 0.7], 0.8, true), Some(Choice::Take { index: 1 }));
        assert_eq!(choose(&[0.8, 0.1], 0.8, true), Some(Choice::Take { index: 0 }));
        // Below δ_s: the candidate closest to δ_s is refined.
        assert_eq!(choose(&[0.2, 0.5, 0.7, 0.1], 0.8, true), Some(Choice::Refine { index: 2 }));
        // Below δ_s with refinement off: the best, unchanged.
        assert_eq!(choose(&[0.2, 0.5, 0.7], 0.8, false), Some(Choice::Take { index: 2 }));
        // Ties go to the first candidate (the greedy one comes first); NaN never wins; no candidate, no choice.
        assert_eq!(choose(&[0.6, 0.6], 0.5, true), Some(Choice::Take { index: 0 }));
        assert_eq!(choose(&[f32::NAN, 0.3], 0.5, true), Some(Choice::Refine { index: 1 }));
        assert_eq!(choose(&[], 0.5, true), None);
        assert_eq!(Choice::Refine { index: 3 }.index(), 3);
    }
}
