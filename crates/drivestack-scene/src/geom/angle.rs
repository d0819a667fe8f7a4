//! Angles: wrapping, unwrapping and interpolation of headings.

use std::f64::consts::{PI, TAU};

/// Wraps an angle to (−π, π] the way navsim's `normalize_angle` does (`atan2(sin, cos)`).
pub fn normalize_angle(a: f64) -> f64 {
    a.sin().atan2(a.cos())
}

/// Wraps an angle to [−π, π) as nuPlan's `principal_value` does (`(a + π) mod 2π − π`); like numpy, the float just
/// below −π rounds to +π.
pub fn principal_value(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// Unwraps a sequence of angles like `numpy.unwrap` (discontinuity π): consecutive differences larger than π
/// are replaced by their 2π complement, so the sequence becomes continuous.
pub fn unwrap_angles(angles: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(angles.len());
    let mut offset = 0.0;
    for (i, &a) in angles.iter().enumerate() {
        if i > 0 {
            let d = a - angles[i - 1];
            // numpy: ddmod = mod(d + π, 2π) − π; ddmod = π where ddmod == −π and d > 0.
            let mut ddmod = (d + PI).rem_euclid(TAU) - PI;
            if ddmod == -PI && d > 0.0 {
                ddmod = PI;
            }
            let correction = ddmod - d;
            if d.abs() >= PI {
                offset += correction;
            }
        }
        out.push(a + offset);
    }
    out
}

/// Interpolates between two headings along the shorter arc; `t` in [0, 1]. The result is wrapped to (−π, π].
pub fn interpolate_heading(a: f64, b: f64, t: f64) -> f64 {
    normalize_angle(a + normalize_angle(b - a) * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_matches_numpy_on_a_wrap() {
        let u = unwrap_angles(&[3.0, -3.0, -2.9]);
        assert!((u[1] - (-3.0 + TAU)).abs() < 1e-12);
        assert!((u[2] - (-2.9 + TAU)).abs() < 1e-12);
    }

    #[test]
    fn principal_value_range() {
        assert!((principal_value(PI) + PI).abs() < 1e-12);
        assert!((normalize_angle(3.0 * PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn heading_interpolation_takes_the_short_way() {
        let h = interpolate_heading(3.0, -3.0, 0.5);
        assert!((h.abs() - PI).abs() < 1e-9, "{h}");
    }
}
