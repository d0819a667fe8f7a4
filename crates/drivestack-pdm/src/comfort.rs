//! Comfort (v1 C, v2 HC; PDMS.md §4.9) and two-frame extended comfort (v2 EC; §4.10), after navsim's
//! `pdm_comfort_metrics.py`.

use crate::savgol::{hypot, np_mean, phase_unwrap, round8, Savgol};
use crate::state::{idx, State, DT};
use drivestack_scene::PACIFICA;
use std::collections::BTreeMap;
use std::sync::{Mutex, OnceLock};

/// Names of the six comfort checks, in navsim's order.
pub const COMFORT_CHECKS: [&str; 6] = ["lon_accel", "lat_accel", "jerk_magnitude", "lon_jerk", "yaw_accel", "yaw_rate"];

/// The filters for one sequence length `n` (time axis arange(n)·0.1).
struct Plans {
    /// v1: acceleration smoothed over the whole sequence (window n) for the lon/lat checks.
    accel_full: Savgol,
    /// v1: jerk from a window-n derivative.
    jerk_full: Savgol,
    accel: Savgol,
    jerk: Savgol,
    yaw_rate: Savgol,
    yaw_accel_3: Savgol,
    yaw_accel_2: Savgol,
}

fn plans(n: usize) -> std::sync::Arc<Plans> {
    static CACHE: OnceLock<Mutex<BTreeMap<usize, std::sync::Arc<Plans>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(BTreeMap::new()));
    let mut guard = cache.lock().unwrap_or_else(|e| e.into_inner());
    guard
        .entry(n)
        .or_insert_with(|| {
            // delta = mean(diff(arange(n) · 0.1)) (numpy's pairwise mean).
            let t: Vec<f64> = (0..n).map(|i| i as f64 * DT).collect();
            let d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            let delta = np_mean(&d);
            std::sync::Arc::new(Plans {
                accel_full: Savgol::new(n, n, 2, 0, 1.0),
                jerk_full: Savgol::new(n, n, 2, 1, delta),
                accel: Savgol::new(n, 8, 2, 0, 1.0),
                jerk: Savgol::new(n, 15, 2, 1, delta),
                yaw_rate: Savgol::new(n, 5, 2, 1, delta),
                yaw_accel_3: Savgol::new(n, 5, 3, 2, delta),
                yaw_accel_2: Savgol::new(n, 5, 2, 2, delta),
            })
        })
        .clone()
}

fn col(states: &[State], c: usize) -> Vec<f64> {
    states.iter().map(|s| s[c]).collect()
}

fn within(v: &[f64], lo: f64, hi: f64) -> bool {
    v.iter().all(|&x| x > lo && x < hi)
}

/// The six comfort checks (`ego_is_comfortable`) on a state sequence with time axis arange(n)·0.1: strict
/// bounds at every step. Sequences shorter than 4 states cannot be filtered and count as comfortable
/// (documented; never the case for the scorer's 41 or 55 states).
pub fn comfort_checks(states: &[State]) -> [bool; 6] {
    let n = states.len();
    if n < 4 {
        return [true; 6];
    }
    let p = plans(n);
    let d = PACIFICA.rear_axle_to_center();
    // Centre-shifted acceleration: a + d·ω² + d·α, added to x only (as navsim's code does).
    let ax_c: Vec<f64> =
        states.iter().map(|s| s[idx::AX] + d * s[idx::YAW_RATE] * s[idx::YAW_RATE] + d * s[idx::YAW_ACCEL]).collect();
    let lon_accel: Vec<f64> = p.accel.apply(&ax_c).into_iter().map(round8).collect();
    let lat_accel: Vec<f64> = p.accel.apply(&col(states, idx::AY)).into_iter().map(round8).collect();
    let mag: Vec<f64> = states.iter().map(|s| hypot(s[idx::AX], s[idx::AY])).collect();
    let mag_accel: Vec<f64> = p.accel.apply(&mag).into_iter().map(round8).collect();
    let jerk_mag: Vec<f64> = p.jerk.apply(&mag_accel).into_iter().map(round8).collect();
    let lon_jerk: Vec<f64> = p.jerk.apply(&lon_accel).into_iter().map(round8).collect();
    let heading = phase_unwrap(&col(states, idx::HEADING));
    let yaw_accel = p.yaw_accel_3.apply(&heading);
    let yaw_rate = p.yaw_rate.apply(&heading);
    [
        within(&lon_accel, -4.05, 2.40),
        within(&lat_accel, -4.89, 4.89),
        within(&jerk_mag, -8.37, 8.37),
        within(&lon_jerk, -4.13, 4.13),
        within(&yaw_accel, -1.93, 1.93),
        within(&yaw_rate, -0.95, 0.95),
    ]
}

/// The six checks as navsim v1.1 computes them (v1 comfort C): no centre shift; the lon / lat accelerations
/// smoothed with a window of the whole sequence (`window_length=n_time`); the jerks differentiated with a
/// window of the whole sequence from the window-8 smoothed acceleration; yaw rate and yaw acceleration with
/// window 5 and rounded to 8 decimals. (PDMS.md §4.9 describes the v2 code only; these v1.1 differences are
/// what reproduces the official v1 comfort checks.)
pub fn comfort_checks_v1(states: &[State]) -> [bool; 6] {
    let n = states.len();
    if n < 4 {
        return [true; 6];
    }
    let p = plans(n);
    let ax = col(states, idx::AX);
    let ay = col(states, idx::AY);
    let r8 = |v: Vec<f64>| -> Vec<f64> { v.into_iter().map(round8).collect() };
    let lon_accel = r8(p.accel_full.apply(&ax));
    let lat_accel = r8(p.accel_full.apply(&ay));
    let mag: Vec<f64> = states.iter().map(|s| hypot(s[idx::AX], s[idx::AY])).collect();
    let jerk_mag = r8(p.jerk_full.apply(&r8(p.accel.apply(&mag))));
    let lon_jerk = r8(p.jerk_full.apply(&r8(p.accel.apply(&ax))));
    let heading = phase_unwrap(&col(states, idx::HEADING));
    let yaw_accel = r8(p.yaw_accel_3.apply(&heading));
    let yaw_rate = r8(p.yaw_rate.apply(&heading));
    [
        within(&lon_accel, -4.05, 2.40),
        within(&lat_accel, -4.89, 4.89),
        within(&jerk_mag, -8.37, 8.37),
        within(&lon_jerk, -4.13, 4.13),
        within(&yaw_accel, -1.93, 1.93),
        within(&yaw_rate, -0.95, 0.95),
    ]
}

/// RMS differences behind extended comfort: acceleration, jerk, yaw rate, yaw acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EcRms {
    pub acceleration: f64,
    pub jerk: f64,
    pub yaw_rate: f64,
    pub yaw_accel: f64,
}

impl EcRms {
    /// EC = 1 iff every RMS is within its threshold (non-strict: 0.7, 0.5, 0.1, 0.1).
    pub fn score(&self) -> f64 {
        let ok = self.acceleration <= 0.7 && self.jerk <= 0.5 && self.yaw_rate <= 0.1 && self.yaw_accel <= 0.1;
        if ok {
            1.0
        } else {
            0.0
        }
    }
}

/// Two-frame extended comfort (§4.10): `cur` = current simulated model states, `prev` = the previous frame's,
/// started `gap_us` earlier. Returns `None` unless 0 < gap < 0.55 s (navsim asserts; one-stage scoring then
/// has no EC and drops its weight).
pub fn extended_comfort(cur: &[State], prev: &[State], gap_us: i64) -> Option<EcRms> {
    let gap_s = gap_us as f64 * 1e-6;
    if !(gap_s > 0.0 && gap_s < 0.55) {
        return None;
    }
    let overlap = (gap_s / DT).round() as usize;
    if overlap == 0 || overlap >= cur.len() || overlap >= prev.len() {
        return None;
    }
    let a = &cur[..cur.len() - overlap];
    let b = &prev[overlap..];
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 5 {
        return None;
    }
    let fa = ec_features(a);
    let fb = ec_features(b);
    let rms = |x: &[f64], y: &[f64]| {
        let sq: Vec<f64> = x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).collect();
        np_mean(&sq).sqrt()
    };
    Some(EcRms {
        acceleration: rms(&fa[0], &fb[0]),
        jerk: rms(&fa[1], &fb[1]),
        yaw_rate: rms(&fa[2], &fb[2]),
        yaw_accel: rms(&fa[3], &fb[3]),
    })
}

/// EC features: rear-axle acceleration magnitude (smoothed, rounded), its jerk, yaw rate, yaw acceleration
/// (polyorder 2, unlike HC's 3).
fn ec_features(states: &[State]) -> [Vec<f64>; 4] {
    let p = plans(states.len());
    let mag: Vec<f64> = states.iter().map(|s| hypot(s[idx::AX], s[idx::AY])).collect();
    let acc: Vec<f64> = p.accel.apply(&mag).into_iter().map(round8).collect();
    let jerk: Vec<f64> = p.jerk.apply(&acc).into_iter().map(round8).collect();
    let heading = phase_unwrap(&col(states, idx::HEADING));
    [acc, jerk, p.yaw_rate.apply(&heading), p.yaw_accel_2.apply(&heading)]
}
