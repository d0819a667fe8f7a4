//! Savitzky–Golay filtering with scipy's `savgol_filter(mode="interp")` semantics (PDMS.md §4.9), and the
//! numpy helpers the comfort metrics need (`np.round`, pairwise `sum`, `_phase_unwrap`).
//!
//! scipy: coefficients = least-squares polynomial fit over the window evaluated at `pos` (window//2 for odd
//! windows, window//2 − 0.5 for even ones), applied by `convolve1d`, whose origin shift makes an even window's
//! output at i the fit over x[i−w/2+1 … i+w/2] evaluated at i + 0.5 (the half-sample shift); the first and last
//! window//2 outputs are instead a polynomial fit over the first / last `window` samples, evaluated at the
//! sample positions. Both are linear in the input, so each filter is precomputed once as per-output weights.

use std::f64::consts::TAU;

/// Weights `w` such that Σ_k w_k·x_k is the `deriv`-th derivative at `at` of the degree-`order` least-squares
/// polynomial through the points (`z_k`, x_k). Solved in a centred, scaled basis (well conditioned).
fn fit_weights(z: &[f64], order: usize, deriv: usize, at: f64) -> Vec<f64> {
    let n = z.len();
    let p = order + 1;
    let c = z.iter().sum::<f64>() / n as f64;
    let s = z.iter().map(|v| (v - c).abs()).fold(0.0f64, f64::max).max(1.0);
    let u: Vec<f64> = z.iter().map(|v| (v - c) / s).collect();
    // Gram matrix G = V Vᵀ (p × p) with V[r][k] = u_k^r.
    let mut g = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..p {
            g[i * p + j] = u.iter().map(|uk| uk.powi((i + j) as i32)).sum();
        }
    }
    // e = derivative functional in the scaled basis: d^d/dz^d (u^r) at `at` = r!/(r−d)! u0^(r−d) / s^d.
    let u0 = (at - c) / s;
    let mut e = vec![0.0; p];
    for (r, er) in e.iter_mut().enumerate() {
        if r >= deriv {
            let falling: f64 = ((r - deriv + 1)..=r).map(|k| k as f64).product();
            *er = falling * u0.powi((r - deriv) as i32) / s.powi(deriv as i32);
        }
    }
    // λ = G⁻¹ e (Gaussian elimination with partial pivoting; p ≤ 4), w_k = Σ_r λ_r u_k^r.
    let lambda = solve_small(&mut g, &mut e, p);
    u.iter().map(|uk| (0..p).map(|r| lambda[r] * uk.powi(r as i32)).sum()).collect()
}

fn solve_small(a: &mut [f64], b: &mut [f64], n: usize) -> Vec<f64> {
    for c in 0..n {
        let piv =
            (c..n).max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs())).expect("non-empty pivot range");
        if piv != c {
            for k in 0..n {
                a.swap(c * n + k, piv * n + k);
            }
            b.swap(c, piv);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| a[i * n + k] * x[k]).sum();
        x[i] = (b[i] - s) / a[i * n + i];
    }
    x
}

/// A precomputed `savgol_filter` for inputs of length `n`: per output, the first input index and weights.
#[derive(Debug, Clone)]
pub struct Savgol {
    n: usize,
    rows: Vec<(usize, Vec<f64>)>,
}

impl Savgol {
    /// `savgol_filter(x, window, order, deriv, delta, mode="interp")` for `x` of length `n`; `window` is clipped
    /// to `n` (as the comfort code does with `min(window, n)`). Panics only for `order ≥ window` (an internal
    /// constant, never data).
    pub fn new(n: usize, window: usize, order: usize, deriv: usize, delta: f64) -> Self {
        let w = window.min(n);
        assert!(order < w, "savgol: polyorder must be less than window_length");
        let scale = 1.0 / delta.powi(deriv as i32);
        let half = w / 2;
        let pos = if w & 1 == 0 { half as f64 - 0.5 } else { half as f64 };
        // Interior: output i uses x[i − h … i − h + w − 1] with h = pos rounded down.
        let h = if w & 1 == 0 { half - 1 } else { half };
        let z: Vec<f64> = (0..w).map(|k| k as f64).collect();
        let interior: Vec<f64> = fit_weights(&z, order, deriv, pos).into_iter().map(|v| v * scale).collect();
        let mut rows = Vec::with_capacity(n);
        for i in 0..n {
            if i < half {
                rows.push((0, fit_weights(&z, order, deriv, i as f64).into_iter().map(|v| v * scale).collect()));
            } else if i >= n - half {
                let start = n - w;
                let at = (i - start) as f64;
                rows.push((start, fit_weights(&z, order, deriv, at).into_iter().map(|v| v * scale).collect()));
            } else {
                rows.push((i - h, interior.clone()));
            }
        }
        Self { n, rows }
    }

    /// Filters `x` (length `n`).
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        debug_assert_eq!(x.len(), self.n);
        self.rows.iter().map(|(s, w)| w.iter().zip(&x[*s..]).map(|(a, b)| a * b).sum()).collect()
    }
}

/// `x.hypot(y)`, skipping the library call when `y` is zero: `hypot(x, ±0)` is `|x|` exactly (C11 F.10.4.3,
/// which the platform's `hypot` follows), and the simulator's states have zero lateral velocity and
/// acceleration.
pub fn hypot(x: f64, y: f64) -> f64 {
    if y == 0.0 {
        x.abs()
    } else {
        x.hypot(y)
    }
}

/// `np.round(x, 8)`: `rint(x · 1e8) / 1e8` (ties to even).
pub fn round8(x: f64) -> f64 {
    (x * 1e8).round_ties_even() / 1e8
}

/// numpy's pairwise summation (`np.sum` / `np.mean` of a contiguous float64 array).
pub fn np_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut r = 0.0;
        for v in a {
            r += v;
        }
        r
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - n % 8 {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        np_sum(&a[..n2]) + np_sum(&a[n2..])
    }
}

/// `np.mean`.
pub fn np_mean(a: &[f64]) -> f64 {
    np_sum(a) / a.len() as f64
}

/// `_phase_unwrap`: h − 2π·cumsum(round(diff(h) / 2π)).
pub fn phase_unwrap(h: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(h.len());
    let mut adj = 0.0;
    for (i, &v) in h.iter().enumerate() {
        if i > 0 {
            adj += ((h[i] - h[i - 1]) / TAU).round_ties_even();
        }
        out.push(v - TAU * adj);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// scipy.signal.savgol_coeffs(8, 2) (use="conv"), reversed into natural order.
    #[test]
    fn even_window_interior_weights_have_the_half_sample_shift() {
        let f = Savgol::new(20, 8, 2, 0, 1.0);
        let (start, w) = &f.rows[10];
        assert_eq!(*start, 7, "window 8 output at i uses x[i-3 .. i+4]");
        // Fit over 8 points evaluated at the centre 3.5: symmetric weights.
        for k in 0..4 {
            assert!((w[k] - w[7 - k]).abs() < 1e-15);
        }
        // On a quadratic the fit is exact: output at i = q(i + 0.5).
        let q = |t: f64| 0.3 * t * t - 2.0 * t + 1.0;
        let x: Vec<f64> = (0..20).map(|i| q(i as f64)).collect();
        let y = f.apply(&x);
        assert!((y[10] - q(10.5)).abs() < 1e-10, "{} vs {}", y[10], q(10.5));
        // Edges are polyfit values at the sample positions themselves (no shift).
        assert!((y[0] - q(0.0)).abs() < 1e-10 && (y[19] - q(19.0)).abs() < 1e-10);
    }

    #[test]
    fn derivatives_scale_by_delta() {
        let f = Savgol::new(30, 15, 2, 1, 0.1);
        let x: Vec<f64> = (0..30).map(|i| 3.0 * (i as f64 * 0.1)).collect();
        assert!(f.apply(&x).iter().all(|v| (v - 3.0).abs() < 1e-10));
        let g = Savgol::new(30, 5, 3, 2, 0.1);
        let x: Vec<f64> = (0..30).map(|i| (i as f64 * 0.1).powi(2)).collect();
        assert!(g.apply(&x).iter().all(|v| (v - 2.0).abs() < 1e-8));
    }

    #[test]
    fn hypot_with_a_zero_leg_is_the_absolute_value() {
        for x in [0.0, -0.0, 1e-310, -3.25, 7.1e300, f64::INFINITY, f64::NEG_INFINITY, 0.1 + 0.2] {
            for z in [0.0, -0.0] {
                assert_eq!(hypot(x, z).to_bits(), x.hypot(z).to_bits(), "{x}");
            }
        }
        assert!(hypot(f64::NAN, 0.0).is_nan());
        assert_eq!(hypot(3.0, 4.0), 5.0);
    }

    #[test]
    fn numpy_helpers() {
        assert_eq!(round8(0.123456785), 0.12345678, "ties to even at 8 decimals (as the float lands)");
        let v: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
        assert!((np_sum(&v) - 78.0).abs() < 1e-12);
        let u = phase_unwrap(&[3.1, -3.1, -3.0]);
        assert!((u[1] - (-3.1 + TAU)).abs() < 1e-15);
    }
}
