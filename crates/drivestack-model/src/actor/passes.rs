//! Counts of the actor's passes on the current thread: encoder runs, decoder prefills and incremental decoding
//! steps. They make the inference path's cost claims checkable (paper Fig. S1: K candidates pay the encoders and
//! the prefill once, the further candidates one batched action tail), by tests and by whoever profiles a
//! planner. Per thread (a thread-local cell), so concurrent work elsewhere does not move them; one add per pass.

use std::cell::Cell;

/// Passes run by actors on this thread since it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PassCounts {
    /// BEV encoder runs (one per encoded batch of observations).
    pub bev_encoder: u64,
    /// Vision tower runs (one per encoded batch of front images).
    pub vision_encoder: u64,
    /// Decoder passes over a whole prompt that keep its cache ([`super::Actor::prefill_prepared`]).
    pub prefill: u64,
    /// Incremental decoder steps (one per generated position of a batch of rows).
    pub decode_step: u64,
}

impl PassCounts {
    /// What ran between `earlier` and `self` (both read on this thread; a count from elsewhere gives 0, not a
    /// wrap-around).
    pub fn since(self, earlier: PassCounts) -> PassCounts {
        PassCounts {
            bev_encoder: self.bev_encoder.saturating_sub(earlier.bev_encoder),
            vision_encoder: self.vision_encoder.saturating_sub(earlier.vision_encoder),
            prefill: self.prefill.saturating_sub(earlier.prefill),
            decode_step: self.decode_step.saturating_sub(earlier.decode_step),
        }
    }
}

thread_local! {
    static COUNTS: Cell<PassCounts> = const { Cell::new(PassCounts { bev_encoder: 0, vision_encoder: 0, prefill: 0, decode_step: 0 }) };
}

/// The passes run on this thread so far.
pub fn pass_counts() -> PassCounts {
    COUNTS.with(Cell::get)
}

/// Adds one pass of the kind `f` increments.
pub(crate) fn count(f: impl FnOnce(&mut PassCounts)) {
    COUNTS.with(|c| {
        let mut v = c.get();
        f(&mut v);
        c.set(v);
    });
}
