//! Trajectory → 41 reference states at 0.1 s (PDMS.md §3.1): nuPlan's `InterpolatedTrajectory` sampled by
//! navsim's `get_trajectory_as_array`, with the float-seconds round trip of the time stamps replicated so the
//! sampled times (and so the positions) match the official code to the microsecond.

use crate::state::{idx, State, NUM_STATES};
use drivestack_scene::geom::{principal_value, unwrap_angles};

/// `TimePoint.time_s` (`time_us · 1e-6`).
fn time_s(us: i64) -> f64 {
    us as f64 * 1e-6
}

/// Knot times of an 8-pose trajectory (`_get_fixed_timesteps`: `arange(0, 4, 0.5) + 0.5 + t0_s`, then
/// `TimePoint(int(t · 1e6))`).
pub fn knot_times_us(t0_us: i64, n: usize) -> Vec<i64> {
    let t0 = time_s(t0_us);
    (0..n).map(|k| (((k as f64 * 0.5) + 0.5 + t0) * 1e6) as i64).collect()
}

/// The 41 sampling times (`arange(0, 4.1, 0.1) + t0_s`, `int(t · 1e6)`), before clipping.
pub fn sample_times_us(t0_us: i64) -> [i64; NUM_STATES] {
    let t0 = time_s(t0_us);
    let mut out = [0i64; NUM_STATES];
    for (i, o) in out.iter_mut().enumerate() {
        *o = ((i as f64 * 0.1 + t0) * 1e6) as i64;
    }
    out
}

/// Ego-local poses → global by SE(2) matrix composition with `origin` (nuPlan `relative_to_absolute_poses`).
pub fn relative_to_absolute(origin: [f64; 3], rel: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let (s0, c0) = origin[2].sin_cos();
    rel.iter()
        .map(|p| {
            let (s, c) = p[2].sin_cos();
            let x = c0 * p[0] + -s0 * p[1] + origin[0];
            let y = s0 * p[0] + c0 * p[1] + origin[1];
            let m00 = c0 * c + -s0 * s;
            let m10 = s0 * c + c0 * s;
            [x, y, m10.atan2(m00)]
        })
        .collect()
}

/// Linear interpolation of state knots like scipy's `interp1d` (searchsorted-left, so a sample on an inner
/// knot is evaluated on the segment before it) with the heading unwrapped over the knots and re-wrapped to
/// [−π, π). `times` must be within the knots' span (callers clip).
pub fn interpolate_states(knot_us: &[i64], knots: &[State], times: &[i64]) -> Vec<State> {
    debug_assert!(knot_us.len() == knots.len() && knots.len() >= 2);
    let xs: Vec<f64> = knot_us.iter().map(|&t| t as f64).collect();
    let headings: Vec<f64> = knots.iter().map(|s| s[idx::HEADING]).collect();
    let unwrapped = unwrap_angles(&headings);
    let n = xs.len();
    times
        .iter()
        .map(|&t| {
            let tf = t as f64;
            let hi = xs.partition_point(|&x| x < tf).clamp(1, n - 1);
            let lo = hi - 1;
            let (x_lo, x_hi) = (xs[lo], xs[hi]);
            let f = |y_lo: f64, y_hi: f64| (y_hi - y_lo) / (x_hi - x_lo) * (tf - x_lo) + y_lo;
            let mut s = [0.0; 11];
            for (c, v) in s.iter_mut().enumerate() {
                *v = if c == idx::HEADING {
                    principal_value(f(unwrapped[lo], unwrapped[hi]))
                } else {
                    f(knots[lo][c], knots[hi][c])
                };
            }
            s
        })
        .collect()
}

/// The 41 reference states of an ego-local 8-pose trajectory starting from `initial` at `t0_us`
/// (`transform_trajectory` + `get_trajectory_as_array`): knots = initial state + 8 global poses with zero
/// velocity / acceleration; sampled at the 41 times clipped to the knot span.
pub fn trajectory_reference(t0_us: i64, initial: &State, local: &[[f64; 3]]) -> Vec<State> {
    let abs = relative_to_absolute([initial[idx::X], initial[idx::Y], initial[idx::HEADING]], local);
    let mut knot_us = vec![t0_us];
    knot_us.extend(knot_times_us(t0_us, local.len()));
    let mut knots = vec![*initial];
    knots.extend(abs.iter().map(|p| {
        let mut s = [0.0; 11];
        s[..3].copy_from_slice(p);
        s
    }));
    sample_clipped(&knot_us, &knots, &sample_times_us(t0_us))
}

/// Samples knots at `times` clipped to [first, last] knot time.
pub fn sample_clipped(knot_us: &[i64], knots: &[State], times: &[i64]) -> Vec<State> {
    let (lo, hi) = (knot_us[0], knot_us[knot_us.len() - 1]);
    let clipped: Vec<i64> = times.iter().map(|&t| t.clamp(lo, hi)).collect();
    interpolate_states(knot_us, knots, &clipped)
}

/// The PDM-Closed reference rows `[dt, x, y, heading]` (global) as 41 states, sampled like a trajectory. Only
/// x, y, heading reach the simulator; the dynamic columns of the first knot are the initial state's (as in the
/// metric cache, whose first PDM-Closed state carries the ego's velocity), the others are 0.
pub fn pdm_reference_states(t0_us: i64, initial: &State, rows: &[[f64; 4]]) -> Vec<State> {
    let knot_us: Vec<i64> = rows.iter().map(|r| crate::cache::history_us(t0_us, r[0])).collect();
    let knots: Vec<State> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut s = if i == 0 { *initial } else { [0.0; 11] };
            s[..3].copy_from_slice(&r[1..4]);
            s
        })
        .collect();
    sample_clipped(&knot_us, &knots, &sample_times_us(t0_us))
}

/// The HC history (PDMS.md §4.9): the logged past states sampled at `arange(start_us, end_us, 100000)[:-1]`
/// (t = −1.5 … −0.2 s for the usual 4 knots: 14 states, the −0.1 s sample dropped).
pub fn history_states(t0_us: i64, hist: &[crate::cache::HistoryState]) -> Vec<State> {
    let knot_us: Vec<i64> = hist.iter().map(|h| crate::cache::history_us(t0_us, h.dt)).collect();
    let knots: Vec<State> =
        hist.iter().map(|h| [h.x, h.y, h.heading, h.vx, h.vy, h.ax, h.ay, 0.0, 0.0, 0.0, 0.0]).collect();
    let (start, end) = (knot_us[0], knot_us[knot_us.len() - 1]);
    let mut times: Vec<i64> = (0..).map(|k| start + k * 100_000).take_while(|&t| t < end).collect();
    times.pop();
    interpolate_states(&knot_us, &knots, &times)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epoch_timestamps_round_trip_through_float_seconds() {
        // At an epoch-sized t0 some of the 41 sampling times come out 1 µs early, as in the official code.
        let t0 = 1_630_000_000_123_457i64;
        let times = sample_times_us(t0);
        let off: Vec<i64> = times.iter().enumerate().map(|(i, &t)| t - (t0 + i as i64 * 100_000)).collect();
        // Python: [int((k*0.1 + t0*1e-6)*1e6) - t0 - k*100000 for k in range(41)] is -1 at k = 1, 6, 11, … 36.
        let early: Vec<usize> = (0..41).filter(|&k| off[k] != 0).collect();
        assert_eq!(early, vec![1, 6, 11, 16, 21, 26, 31, 36]);
        assert!(off.iter().all(|&o| o == 0 || o == -1));
        assert_eq!(sample_times_us(1_000_000_000)[7], 1_000_700_000);
    }

    #[test]
    fn inner_knot_samples_use_the_segment_before() {
        let k = [0i64, 10, 20];
        let a = [0.0; 11];
        let mut b = [0.0; 11];
        let mut c = [0.0; 11];
        b[0] = 0.1 + 0.2; // not exactly 0.3
        c[0] = 5.0;
        let s = interpolate_states(&k, &[a, b, c], &[10]);
        let expect = (b[0] - a[0]) / 10.0 * 10.0 + a[0];
        assert_eq!(s[0][0], expect);
    }
}
