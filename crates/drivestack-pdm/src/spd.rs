//! Dense symmetric positive definite solves for the LQR tracker's least-squares fits (PDMS.md §3.2): Cholesky
//! factorisation, forward / backward substitution and one step of iterative refinement, on fixed-size
//! row-major matrices.
//!
//! The arithmetic is the plain textbook one — every entry is accumulated in the same order, operation by
//! operation, as a row-by-row loop would — so results are bit-for-bit those of the straightforward
//! implementation. Speed comes only from evaluating independent accumulations side by side (four rows of the
//! factor or of the residual at once), which keeps the floating-point pipeline busy instead of waiting on one
//! dependency chain, and from factorising a matrix once when many right-hand sides share it.

/// A factorised `N × N` SPD matrix: the matrix itself (for the refinement residual), its Cholesky factor `L`
/// and `Lᵀ` (row `i` of `Lᵀ` = column `i` of `L`, for a contiguous backward substitution).
#[derive(Debug, Clone)]
pub struct Factored<const N: usize> {
    m: [[f64; N]; N],
    l: [[f64; N]; N],
    lt: [[f64; N]; N],
}

/// `Σ` over an empty sequence as `Iterator::sum` starts it (the accumulation start of the residual).
fn sum_start() -> f64 {
    std::iter::empty::<f64>().sum()
}

/// In-place Cholesky factorisation of the lower triangle of `a` (`a[i][j]`, `j ≤ i`, becomes `L[i][j]`).
/// Returns false when the matrix is not numerically positive definite (a pivot ≤ 0 or NaN).
fn factor_in_place<const N: usize>(a: &mut [[f64; N]; N]) -> bool {
    for j in 0..N {
        let (top, bottom) = a.split_at_mut(j + 1);
        let row_j = &mut top[j];
        let mut d = row_j[j];
        for k in 0..j {
            d -= row_j[k] * row_j[k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        row_j[j] = d;
        let rj = &row_j[..j];
        // L[i][j] = (a[i][j] − Σ_{k<j} L[i][k]·L[j][k]) / L[j][j] for every i > j: independent rows, four at a
        // time, each summed in ascending k.
        let mut quads = bottom.chunks_exact_mut(4);
        for quad in &mut quads {
            let [r0, r1, r2, r3] = quad else { unreachable!("chunks_exact_mut(4) yields 4 rows") };
            let (mut s0, mut s1, mut s2, mut s3) = (r0[j], r1[j], r2[j], r3[j]);
            for (k, &x) in rj.iter().enumerate() {
                s0 -= r0[k] * x;
                s1 -= r1[k] * x;
                s2 -= r2[k] * x;
                s3 -= r3[k] * x;
            }
            r0[j] = s0 / d;
            r1[j] = s1 / d;
            r2[j] = s2 / d;
            r3[j] = s3 / d;
        }
        for r in quads.into_remainder() {
            let mut s = r[j];
            for (k, &x) in rj.iter().enumerate() {
                s -= r[k] * x;
            }
            r[j] = s / d;
        }
    }
    true
}

impl<const N: usize> Factored<N> {
    /// Factorises `m` (only its lower triangle is read by the factorisation; the whole of it by the
    /// refinement). `None` when `m` is not numerically positive definite.
    pub fn new(m: [[f64; N]; N]) -> Option<Self> {
        let mut l = m;
        if !factor_in_place(&mut l) {
            return None;
        }
        let mut lt = [[0.0; N]; N];
        for (i, row) in l.iter().enumerate() {
            for (k, &v) in row.iter().enumerate().take(i + 1) {
                lt[k][i] = v;
            }
        }
        Some(Self { m, l, lt })
    }

    /// Solves `L Lᵀ x = b` in place.
    fn substitute(&self, b: &mut [f64; N]) {
        // Forward: b[i] = (b[i] − Σ_{k<i} L[i][k]·b[k]) / L[i][i], ascending k. Four rows at a time: their sums
        // over the rows solved before the block run side by side, then the block's triangle in order.
        let mut i = 0;
        while i + 4 <= N {
            let rows = [&self.l[i], &self.l[i + 1], &self.l[i + 2], &self.l[i + 3]];
            let mut s = [b[i], b[i + 1], b[i + 2], b[i + 3]];
            for (k, &bk) in b[..i].iter().enumerate() {
                s[0] -= rows[0][k] * bk;
                s[1] -= rows[1][k] * bk;
                s[2] -= rows[2][k] * bk;
                s[3] -= rows[3][k] * bk;
            }
            for r in 0..4 {
                for q in 0..r {
                    s[r] -= rows[r][i + q] * b[i + q];
                }
                b[i + r] = s[r] / rows[r][i + r];
            }
            i += 4;
        }
        while i < N {
            let row = &self.l[i];
            let mut s = b[i];
            for (k, &bk) in b[..i].iter().enumerate() {
                s -= row[k] * bk;
            }
            b[i] = s / row[i];
            i += 1;
        }
        // Backward: b[i] = (b[i] − Σ_{k>i} L[k][i]·b[k]) / L[i][i], ascending k (a single dependency chain).
        for i in (0..N).rev() {
            let col = &self.lt[i];
            let mut s = b[i];
            for k in i + 1..N {
                s -= col[k] * b[k];
            }
            b[i] = s / col[i];
        }
    }

    /// `b − m·x`, each row's product summed in ascending column order from `Iterator::sum`'s start.
    fn residual(&self, b: &[f64; N], x: &[f64; N]) -> [f64; N] {
        let mut r = [0.0; N];
        let z = sum_start();
        let mut i = 0;
        while i + 4 <= N {
            let (m0, m1, m2, m3) = (&self.m[i], &self.m[i + 1], &self.m[i + 2], &self.m[i + 3]);
            let (mut s0, mut s1, mut s2, mut s3) = (z, z, z, z);
            for (j, &xj) in x.iter().enumerate() {
                s0 += m0[j] * xj;
                s1 += m1[j] * xj;
                s2 += m2[j] * xj;
                s3 += m3[j] * xj;
            }
            r[i] = b[i] - s0;
            r[i + 1] = b[i + 1] - s1;
            r[i + 2] = b[i + 2] - s2;
            r[i + 3] = b[i + 3] - s3;
            i += 4;
        }
        while i < N {
            let mut s = z;
            for (j, &xj) in x.iter().enumerate() {
                s += self.m[i][j] * xj;
            }
            r[i] = b[i] - s;
            i += 1;
        }
        r
    }

    /// Solves `m x = b` with one step of iterative refinement (keeps the ill-conditioned curvature fit of
    /// near-standstill plans as close to the pseudo-inverse as double precision allows).
    pub fn solve(&self, b: &[f64; N]) -> [f64; N] {
        let mut x = *b;
        self.substitute(&mut x);
        let mut r = self.residual(b, &x);
        self.substitute(&mut r);
        for (xi, ri) in x.iter_mut().zip(&r) {
            *xi += ri;
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The straightforward row-by-row implementation the fast one must equal bit for bit.
    fn naive_solve(m: &[f64], n: usize, b: &[f64]) -> Option<Vec<f64>> {
        let mut a = m.to_vec();
        for j in 0..n {
            let mut d = a[j * n + j];
            for k in 0..j {
                d -= a[j * n + k] * a[j * n + k];
            }
            if d.is_nan() || d <= 0.0 {
                return None;
            }
            let d = d.sqrt();
            a[j * n + j] = d;
            for i in j + 1..n {
                let mut s = a[i * n + j];
                for k in 0..j {
                    s -= a[i * n + k] * a[j * n + k];
                }
                a[i * n + j] = s / d;
            }
        }
        let subst = |b: &mut [f64]| {
            for i in 0..n {
                let mut s = b[i];
                for k in 0..i {
                    s -= a[i * n + k] * b[k];
                }
                b[i] = s / a[i * n + i];
            }
            for i in (0..n).rev() {
                let mut s = b[i];
                for k in i + 1..n {
                    s -= a[k * n + i] * b[k];
                }
                b[i] = s / a[i * n + i];
            }
        };
        let mut x = b.to_vec();
        subst(&mut x);
        let mut r: Vec<f64> = (0..n).map(|i| b[i] - (0..n).map(|j| m[i * n + j] * x[j]).sum::<f64>()).collect();
        subst(&mut r);
        for (xi, ri) in x.iter_mut().zip(&r) {
            *xi += ri;
        }
        Some(x)
    }

    /// A deterministic SPD matrix `GᵀG + δI` with awkward entries (a tiny LCG, no seeded crate needed).
    fn spd<const N: usize>(seed: u64, delta: f64) -> ([[f64; N]; N], [f64; N]) {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let g: Vec<f64> = (0..N * N).map(|_| next()).collect();
        let mut m = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                m[i][j] = (0..N).map(|k| g[k * N + i] * g[k * N + j]).sum::<f64>() + if i == j { delta } else { 0.0 };
            }
        }
        let b = std::array::from_fn(|_| next() * 10.0);
        (m, b)
    }

    fn check<const N: usize>(seed: u64, delta: f64) {
        let (m, b) = spd::<N>(seed, delta);
        let flat: Vec<f64> = m.iter().flatten().copied().collect();
        let fast = Factored::new(m).expect("spd").solve(&b);
        let slow = naive_solve(&flat, N, &b).expect("spd");
        for i in 0..N {
            assert_eq!(fast[i].to_bits(), slow[i].to_bits(), "N = {N}, seed {seed}, entry {i}");
        }
        // And it is a solution.
        for i in 0..N {
            let r: f64 = (0..N).map(|j| m[i][j] * fast[j]).sum();
            assert!((r - b[i]).abs() < 1e-6 * (1.0 + b[i].abs()), "residual {i}");
        }
    }

    #[test]
    fn equals_the_row_by_row_solver_bit_for_bit() {
        for seed in 0..6 {
            check::<40>(seed, 1e-3);
            check::<37>(seed, 1.0);
            check::<3>(seed, 0.5);
            check::<5>(seed, 1e-6);
        }
    }

    #[test]
    fn rejects_indefinite_and_nan() {
        assert!(Factored::new([[1.0, 2.0], [2.0, 1.0]]).is_none(), "indefinite");
        assert!(Factored::new([[f64::NAN, 0.0], [0.0, 1.0]]).is_none(), "NaN pivot");
        let f = Factored::new([[4.0, 2.0, 0.6], [2.0, 5.0, 1.0], [0.6, 1.0, 3.0]]).expect("spd");
        let x = f.solve(&[1.0, 2.0, 3.0]);
        let m = [[4.0, 2.0, 0.6], [2.0, 5.0, 1.0], [0.6, 1.0, 3.0]];
        for i in 0..3 {
            let r: f64 = (0..3).map(|j| m[i][j] * x[j]).sum();
            assert!((r - [1.0, 2.0, 3.0][i]).abs() < 1e-14);
        }
    }
}
