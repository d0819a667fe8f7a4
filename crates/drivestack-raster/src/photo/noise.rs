//! Deterministic hash noise: white noise per integer lattice point and smooth value noise, seeded.

/// A 64-bit mix of three integers and a seed (SplitMix64 finaliser).
#[inline]
pub(crate) fn hash3(x: i64, y: i64, z: u64, seed: u64) -> u64 {
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [x as u64, y as u64, z] {
        h = h.wrapping_add(v).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 31;
    }
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 29)
}

/// Uniform in [0, 1) from a hash.
#[inline]
pub(crate) fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth value noise in [0, 1) at `(x, y)` (lattice spacing 1), seeded.
#[inline]
pub(crate) fn value_noise(x: f64, y: f64, seed: u64) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = ((x - fx) as f32, (y - fy) as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let v = |dx: i64, dy: i64| unit(hash3(ix + dx, iy + dy, 0, seed));
    let a = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
    let b = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
    a + (b - a) * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_seeded_bounded_and_continuous() {
        assert_eq!(value_noise(3.3, -7.1, 5), value_noise(3.3, -7.1, 5));
        assert_ne!(value_noise(3.3, -7.1, 5), value_noise(3.3, -7.1, 6));
        let mut prev = value_noise(0.0, 0.5, 1);
        for i in 1..1000 {
            let v = value_noise(i as f64 * 0.01, 0.5, 1);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "jump at {i}");
            prev = v;
        }
        // Lattice values are the hashed ones.
        assert_eq!(value_noise(2.0, 3.0, 9), unit(hash3(2, 3, 0, 9)));
    }
}
