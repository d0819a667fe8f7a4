//! A tiny seeded uniform generator for the unit tests of the fast kernels (Knuth's 64-bit LCG): random
//! geometry without a dependency, the same numbers on every platform.

/// Uniform numbers in [0, 1) from `seed`.
pub(crate) fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}
