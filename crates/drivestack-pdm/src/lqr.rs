//! The batch LQR tracker of the PDM simulator (PDMS.md §3.2; navsim `batch_lqr.py` / `batch_lqr_utils.py`, a
//! re-implementation of nuPlan's `LQRTracker`), for one proposal at a time (proposals do not interact).
//!
//! The reference velocity and curvature profiles come from regularised least squares. navsim solves the
//! normal equations with `np.linalg.pinv`; both systems are symmetric positive definite for finite input
//! (AᵀA has full column rank for the velocity fit; the curvature fit adds a diagonal ≥ 1e-10), so `pinv` is
//! the inverse and a Cholesky solve gives the same solution up to rounding (checked against the official
//! simulated states to ≤ 1e-9, see the tests).

use crate::spd::Factored;
use crate::state::{idx, State, DT};
use drivestack_scene::geom::normalize_angle;
use drivestack_scene::PACIFICA;
use std::cell::RefCell;
use std::sync::OnceLock;

/// Tracking horizon in steps.
pub const TRACKING_HORIZON: usize = 10;
const JERK_PENALTY: f64 = 1e-4;
const CURVATURE_RATE_PENALTY: f64 = 1e-2;
const INITIAL_CURVATURE_PENALTY: f64 = 1e-10;
const STOPPING_GAIN: f64 = 0.5;
const STOPPING_VELOCITY: f64 = 0.2;
const Q_LON: f64 = 10.0;
const R_LON: f64 = 1.0;
const Q_LAT: [f64; 3] = [1.0, 10.0, 0.0];
const R_LAT: f64 = 1.0;

/// Number of profile steps: 40 (one per simulation step).
pub const M: usize = 40;

/// `cumsum([x0, d0·dt, d1·dt, …])` (`_generate_profile_from_initial_condition_and_derivatives`).
fn profile(x0: f64, derivs: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(derivs.len() + 1);
    let mut acc = x0;
    out.push(acc);
    for d in derivs {
        acc += d * DT;
        out.push(acc);
    }
    out
}

/// Normal matrix of a "cumulative" design: `A[k, 0] = w0·g_k`, `A[k, j] = w1·g_k` for 1 ≤ j ≤ k (0 for j > k),
/// where `gg[k]` = squared row norm factor. Entry (i, j) = wi·wj·Σ_{k ≥ max(i, j, 1 if either > 0)} gg[k].
fn cumulative_normal_matrix(gg: &[f64; M], w0: f64, w1: f64, m: &mut [[f64; M]; M]) {
    // suffix[k] = Σ_{k' ≥ k} gg[k'].
    let mut suffix = [0.0; M + 1];
    for k in (0..M).rev() {
        suffix[k] = suffix[k + 1] + gg[k];
    }
    // Entry (i, j) = (wi·wj)·suffix[max(i, j)], evaluated in that order; the two weight products of a row are
    // computed once.
    for (i, row) in m.iter_mut().enumerate() {
        let wi = if i == 0 { w0 } else { w1 };
        let (w_first, w_rest) = (wi * w0, wi * w1);
        row[0] = w_first * suffix[i];
        for (j, v) in row.iter_mut().enumerate().skip(1) {
            *v = w_rest * suffix[i.max(j)];
        }
    }
}

/// The velocity fit's normal matrix (cumulative design of row factors `gg` plus the jerk penalty RᵀR).
fn velocity_normal_matrix(gg: &[f64; M], m: &mut [[f64; M]; M]) {
    let dt2 = DT * DT;
    cumulative_normal_matrix(gg, DT, dt2, m);
    // Jerk penalty RᵀR with R = [0 | D]. navsim's `_make_banded_difference_matrix` writes `D[:, 1:] = I` and
    // then `D[:, :-1] = −I`, and the second assignment overwrites the +1 of every row but the last: D = −I with
    // one extra +1 at (37, 38). So R row r has −1 at column r + 1, and row 37 also +1 at column 39 (PDMS.md
    // §3.2 describes the intended banded difference; the official states are reproduced only with this one).
    for r in 0..M - 2 {
        m[r + 1][r + 1] += JERK_PENALTY;
    }
    let (a, b) = (M - 2, M - 1);
    m[b][b] += JERK_PENALTY;
    m[a][b] -= JERK_PENALTY;
    m[b][a] -= JERK_PENALTY;
}

/// The factorised velocity-fit matrix of reference headings whose `cos² + sin²` all round to exactly 1 (the
/// common case: then the matrix depends on dt and M only), built once.
fn unit_velocity_factor() -> Option<&'static Factored<M>> {
    static FACTOR: OnceLock<Option<Factored<M>>> = OnceLock::new();
    FACTOR
        .get_or_init(|| {
            let mut f = Factored::zeroed();
            velocity_normal_matrix(&[1.0; M], f.matrix_mut());
            f.factor().then_some(f)
        })
        .as_ref()
}

thread_local! {
    /// Per-thread room for the fits' matrices and factors (three 40 × 40 arrays, not copied per proposal).
    static SCRATCH: RefCell<Box<Factored<M>>> = RefCell::new(Box::new(Factored::zeroed()));
}

/// Reference velocity (40) and curvature (40) profiles of 41 reference poses (PDMS.md §3.2).
/// `None` only for non-finite input.
pub fn reference_profiles(poses: &[State]) -> Option<(Vec<f64>, Vec<f64>)> {
    debug_assert_eq!(poses.len(), M + 1);
    let dt2 = DT * DT;
    // Velocity fit: x = [v0, a0 … a38], rows (2k, 2k+1) = (dx_k, dy_k).
    let mut gg = [0.0; M];
    let mut aty = [0.0; M];
    {
        // (Aᵀy)_j = w_j Σ_{k ≥ j} (c_k dx_k + s_k dy_k).
        let mut proj = [0.0; M];
        for k in 0..M {
            let (s, c) = poses[k][idx::HEADING].sin_cos();
            gg[k] = c * c + s * s;
            let dx = poses[k + 1][idx::X] - poses[k][idx::X];
            let dy = poses[k + 1][idx::Y] - poses[k][idx::Y];
            proj[k] = c * dx + s * dy;
        }
        let mut acc = 0.0;
        for j in (0..M).rev() {
            acc += proj[j];
            aty[j] = if j == 0 { DT } else { dt2 } * acc;
        }
    }
    SCRATCH.with(|scratch| {
        let mut f = scratch.borrow_mut();
        let x = if gg.iter().all(|&g| g == 1.0) {
            unit_velocity_factor()?.solve(&aty)
        } else {
            velocity_normal_matrix(&gg, f.matrix_mut());
            if !f.factor() {
                return None;
            }
            f.solve(&aty)
        };
        let velocity = profile(x[0], &x[1..]);
        // Curvature fit: y = Δθ; A[k, 0] = v_k dt, A[k, j] = v_k dt² (1 ≤ j ≤ k).
        let mut gg = [0.0; M];
        let mut aty = [0.0; M];
        let mut acc = 0.0;
        for k in (0..M).rev() {
            let dtheta = normalize_angle(poses[k + 1][idx::HEADING] - poses[k][idx::HEADING]);
            gg[k] = velocity[k] * velocity[k];
            acc += velocity[k] * dtheta;
            aty[k] = acc;
        }
        for (j, a) in aty.iter_mut().enumerate() {
            *a *= if j == 0 { DT } else { dt2 };
        }
        let m = f.matrix_mut();
        cumulative_normal_matrix(&gg, DT, dt2, m);
        for (i, row) in m.iter_mut().enumerate() {
            row[i] += if i == 0 { INITIAL_CURVATURE_PENALTY } else { CURVATURE_RATE_PENALTY };
        }
        if !f.factor() {
            return None;
        }
        let x = f.solve(&aty);
        let curvature = profile(x[0], &x[1..]);
        Some((velocity, curvature))
    })
}

/// One tracker command: longitudinal acceleration and steering rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub accel: f64,
    pub steering_rate: f64,
}

/// The tracker command at step `i` (0 … 39) from the current simulated `state` toward `reference[i]`.
pub fn track(i: usize, state: &State, reference: &[State], velocity: &[f64], curvature: &[f64]) -> Command {
    let r = &reference[i];
    let x_err = state[idx::X] - r[idx::X];
    let y_err = state[idx::Y] - r[idx::Y];
    let (sh, ch) = r[idx::HEADING].sin_cos();
    let lateral_error = -x_err * sh + y_err * ch;
    let heading_error = normalize_angle(state[idx::HEADING] - r[idx::HEADING]);
    let e = [lateral_error, heading_error, state[idx::STEERING]];
    let v0 = state[idx::VX];

    let ref_idx = (i + TRACKING_HORIZON).min(velocity.len() - 1);
    let v_ref = velocity[ref_idx];
    let mut kappa = [curvature[ref_idx]; TRACKING_HORIZON];
    for (k, c) in curvature[i..ref_idx].iter().enumerate() {
        kappa[k] = *c;
    }

    let stop = v_ref <= STOPPING_VELOCITY && v0 <= STOPPING_VELOCITY;
    let accel = if stop {
        -STOPPING_GAIN * (v0 - v_ref)
    } else {
        // One-step LQR with A = 1, B = horizon·dt, g = 0.
        let b = TRACKING_HORIZON as f64 * DT;
        let err = v0 - v_ref;
        let inverse = -1.0 / (b * Q_LON * b + R_LON);
        inverse * b * Q_LON * err
    };
    if stop {
        return Command { accel, steering_rate: 0.0 };
    }
    // Velocity over the horizon: cumsum([v0, accel·dt, …])[:10].
    let mut v = [0.0; TRACKING_HORIZON];
    let mut acc = v0;
    for vk in v.iter_mut() {
        *vk = acc;
        acc += accel * DT;
    }
    let wb = PACIFICA.wheel_base;
    let mut a = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut bm = [0.0; 3];
    let mut g = [0.0; 3];
    for k in 0..TRACKING_HORIZON {
        let mk = [[1.0, v[k] * DT, 0.0], [0.0, 1.0, v[k] * DT / wb], [0.0, 0.0, 1.0]];
        let affine = [0.0, -kappa[k] * v[k] * DT, 0.0];
        a = matmul3(&mk, &a);
        let nb = matvec3(&mk, &bm);
        bm = [nb[0], nb[1], nb[2] + DT];
        let ng = matvec3(&mk, &g);
        g = [ng[0] + affine[0], ng[1] + affine[1], ng[2] + affine[2]];
    }
    let ae = matvec3(&a, &e);
    let mut e0 = [ae[0] + g[0], ae[1] + g[1], ae[2] + g[2]];
    e0[1] = normalize_angle(e0[1]);
    e0[2] = normalize_angle(e0[2]);
    let btq = [bm[0] * Q_LAT[0], bm[1] * Q_LAT[1], bm[2] * Q_LAT[2]];
    let inverse = -1.0 / (btq[0] * bm[0] + btq[1] * bm[1] + btq[2] * bm[2] + R_LAT);
    let tmp = [inverse * btq[0], inverse * btq[1], inverse * btq[2]];
    Command { accel, steering_rate: tmp[0] * e0[0] + tmp[1] * e0[1] + tmp[2] * e0[2] }
}

fn matmul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut o = [[0.0; 3]; 3];
    for i in 0..3 {
        for k in 0..3 {
            o[i][k] = a[i][0] * b[0][k] + a[i][1] * b[1][k] + a[i][2] * b[2][k];
        }
    }
    o
}

fn matvec3(a: &[[f64; 3]; 3], x: &[f64; 3]) -> [f64; 3] {
    [
        a[0][0] * x[0] + a[0][1] * x[1] + a[0][2] * x[2],
        a[1][0] * x[0] + a[1][1] * x[1] + a[1][2] * x[2],
        a[2][0] * x[0] + a[2][1] * x[1] + a[2][2] * x[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_headings_use_the_shared_factor_with_the_same_result() {
        // Straight heading-0 poses: every cos² + sin² is exactly 1, so the shared factor is used; it must
        // equal a fresh factorisation of the same matrix bit for bit.
        let mut gg = [1.0; M];
        let shared = unit_velocity_factor().expect("spd");
        let mut fresh = Factored::zeroed();
        velocity_normal_matrix(&gg, fresh.matrix_mut());
        assert!(fresh.factor());
        let b: [f64; M] = std::array::from_fn(|k| (k as f64 * 0.37).sin());
        let (x1, x2) = (shared.solve(&b), fresh.solve(&b));
        assert!(x1.iter().zip(&x2).all(|(a, c)| a.to_bits() == c.to_bits()));
        // One ulp off 1 (in the last row factor, which no larger suffix sum absorbs) is a different matrix, so
        // the shared factor must not be used for it.
        gg[M - 1] = 1.0 + f64::EPSILON;
        let (mut m1, mut m2) = ([[0.0; M]; M], [[0.0; M]; M]);
        velocity_normal_matrix(&gg, &mut m1);
        velocity_normal_matrix(&[1.0; M], &mut m2);
        assert_ne!(m1, m2);
    }

    #[test]
    fn constant_speed_straight_line_profiles() {
        let poses: Vec<State> = (0..=M)
            .map(|k| {
                let mut s = [0.0; 11];
                s[0] = 0.8 * k as f64;
                s
            })
            .collect();
        let (v, c) = reference_profiles(&poses).expect("finite");
        assert!(v.iter().all(|x| (x - 8.0).abs() < 1e-9), "{v:?}");
        assert!(c.iter().all(|x| x.abs() < 1e-12));
    }
}
