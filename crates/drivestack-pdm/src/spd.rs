//! Dense symmetric positive definite solves for the LQR tracker's least-squares fits (PDMS.md §3.2): Cholesky
//! factorisation, forward / backward substitution and one step of iterative refinement, on fixed-size
//! row-major matrices.
//!
//! The arithmetic is the plain textbook one — every entry is accumulated in the same order, operation by
//! operation, as a row-by-row loop would — so results are bit-for-bit those of the straightforward
//! implementation (a test holds them to it). Speed comes only from evaluating independent accumulations side
//! by side (the factor and the forward substitution column by column, the residual four rows at once), which
//! keeps the floating-point pipeline busy instead of waiting on one dependency chain, from keeping the
//! matrices in place (no copies of 40 × 40 arrays per solve) and from factorising a matrix once when many
//! right-hand sides share it.

/// A factorised `N × N` SPD matrix: the matrix itself (for the refinement residual) and its Cholesky factor
/// stored by columns (`lt[k][i]` = `L[i][k]`, i ≥ k).
#[derive(Debug, Clone)]
pub struct Factored<const N: usize> {
    m: [[f64; N]; N],
    lt: [[f64; N]; N],
}

/// `Σ` over an empty sequence as `Iterator::sum` starts it (the accumulation start of the residual).
fn sum_start() -> f64 {
    std::iter::empty::<f64>().sum()
}

impl<const N: usize> Factored<N> {
    /// All zeros (factorise after filling [`Factored::matrix_mut`]).
    pub fn zeroed() -> Self {
        Self { m: [[0.0; N]; N], lt: [[0.0; N]; N] }
    }

    /// Factorises `m`. `None` when `m` is not numerically positive definite.
    pub fn new(m: [[f64; N]; N]) -> Option<Self> {
        let mut f = Self { m, lt: [[0.0; N]; N] };
        f.factor().then_some(f)
    }

    /// The matrix, to be filled in place before [`Factored::factor`] (saves copying it around).
    pub fn matrix_mut(&mut self) -> &mut [[f64; N]; N] {
        &mut self.m
    }

    /// Cholesky factorisation of the matrix's lower triangle. Returns false when the matrix is not numerically
    /// positive definite (a pivot ≤ 0 or NaN); the factor is then unusable.
    ///
    /// Column-oriented ("right-looking"): once column k of `L` is known, every entry (i, j) with i ≥ j > k
    /// loses `L[i][k]·L[j][k]`. Each entry thus receives exactly the subtractions of the row-by-row algorithm,
    /// in the same ascending k, so the factor is the same bit for bit; but the updates of one column run over
    /// contiguous memory without a dependency between them, which the compiler vectorises.
    pub fn factor(&mut self) -> bool {
        let (m, lt) = (&self.m, &mut self.lt);
        // lt[k][i] (i ≥ k), the working column k, starts as m[i][k] and ends as L[i][k].
        for (k, col) in lt.iter_mut().enumerate() {
            for (i, v) in col.iter_mut().enumerate().skip(k) {
                *v = m[i][k];
            }
        }
        for k in 0..N {
            let (done, rest) = lt.split_at_mut(k + 1);
            let col = &mut done[k];
            let d = col[k];
            if d.is_nan() || d <= 0.0 {
                return false;
            }
            let d = d.sqrt();
            col[k] = d;
            for v in &mut col[k + 1..] {
                *v /= d;
            }
            for (jj, cj) in rest.iter_mut().enumerate() {
                let j = k + 1 + jj;
                let x = col[j];
                for (t, &lik) in cj[j..].iter_mut().zip(&col[j..]) {
                    *t -= lik * x;
                }
            }
        }
        true
    }

    /// Solves `L Lᵀ x = b` in place.
    fn substitute(&self, b: &mut [f64; N]) {
        let lt = &self.lt;
        // Forward: b[i] = (b[i] − Σ_{k<i} L[i][k]·b[k]) / L[i][i], ascending k — applied column by column (each
        // b[i] still receives its terms in ascending k), contiguous and vectorisable.
        for k in 0..N {
            let bk = b[k] / lt[k][k];
            b[k] = bk;
            for (bi, &lik) in b[k + 1..].iter_mut().zip(&lt[k][k + 1..]) {
                *bi -= lik * bk;
            }
        }
        // Backward: b[i] = (b[i] − Σ_{k>i} L[k][i]·b[k]) / L[i][i], ascending k (a single dependency chain).
        for i in (0..N).rev() {
            let col = &lt[i];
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

    /// A deterministic SPD matrix `GᵀG + δI` with awkward entries (the crate's seeded test generator).
    fn spd<const N: usize>(seed: u64, delta: f64) -> ([[f64; N]; N], [f64; N]) {
        let mut r = crate::test_rng::lcg(seed);
        let mut next = || r() * 2.0 - 1.0;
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
