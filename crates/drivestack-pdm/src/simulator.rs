//! The PDM simulator (PDMS.md §3.2–3.3; navsim `PDMSimulator`): batch LQR tracker + kinematic bicycle model at
//! 10 Hz for 40 steps, from the initial ego state along 41 reference poses → 41 simulated states.

use crate::lqr::{reference_profiles, track, Command};
use crate::state::{idx, State, NUM_STATES};
use drivestack_scene::geom::principal_value;
use drivestack_scene::PACIFICA;
use std::f64::consts::FRAC_PI_3;

const ACCEL_TIME_CONSTANT: f64 = 0.2;
const STEERING_TIME_CONSTANT: f64 = 0.05;
const MAX_STEERING: f64 = FRAC_PI_3;

/// The motion model's step: `TimePoint(100000).time_s` = 100000 · 1e-6 (one ulp below 0.1, as in the official
/// code; the tracker uses the literal 0.1).
fn motion_dt() -> f64 {
    100_000f64 * 1e-6
}

/// One kinematic-bicycle step (`BatchKinematicBicycleModel.propagate_state`): first-order lags on acceleration
/// and steering, explicit Euler on the old state, steering clipped to ±π/3.
pub fn propagate(s: &State, cmd: Command) -> State {
    let dt = motion_dt();
    let accel = s[idx::AX];
    let steering = s[idx::STEERING];
    let ideal_steering = dt * cmd.steering_rate + steering;
    let new_accel = dt / (dt + ACCEL_TIME_CONSTANT) * (cmd.accel - accel) + accel;
    let new_steering_cmd = dt / (dt + STEERING_TIME_CONSTANT) * (ideal_steering - steering) + steering;
    let steering_rate = (new_steering_cmd - steering) / dt;

    let v = s[idx::VX];
    let wb = PACIFICA.wheel_base;
    let mut o = *s;
    o[idx::X] = s[idx::X] + v * s[idx::HEADING].cos() * dt;
    o[idx::Y] = s[idx::Y] + v * s[idx::HEADING].sin() * dt;
    o[idx::HEADING] = principal_value(s[idx::HEADING] + v * steering.tan() / wb * dt);
    o[idx::VX] = s[idx::VX] + new_accel * dt;
    o[idx::VY] = 0.0;
    o[idx::STEERING] = (steering + steering_rate * dt).clamp(-MAX_STEERING, MAX_STEERING);
    o[idx::YAW_RATE] = o[idx::VX] * o[idx::STEERING].tan() / wb;
    o[idx::YAW_ACCEL] = (o[idx::YAW_RATE] - s[idx::YAW_RATE]) / dt;
    o[idx::STEERING_RATE] = steering_rate;
    o[idx::AX] = new_accel;
    o[idx::AY] = 0.0;
    o
}

/// Simulates one proposal: `initial` (state 0) tracked along the 41 `reference` states. `None` only when the
/// reference is not finite (the least-squares systems then have no solution).
pub fn simulate(initial: &State, reference: &[State]) -> Option<Vec<State>> {
    debug_assert_eq!(reference.len(), NUM_STATES);
    let (velocity, curvature) = reference_profiles(reference)?;
    let mut out = Vec::with_capacity(NUM_STATES);
    out.push(*initial);
    for i in 0..NUM_STATES - 1 {
        let cmd = track(i, &out[i], reference, &velocity, &curvature);
        let next = propagate(&out[i], cmd);
        out.push(next);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_step_is_one_ulp_below_a_tenth() {
        assert_eq!(motion_dt(), 0.09999999999999999);
        let mut s = [0.0; 11];
        s[idx::VX] = 8.0;
        let o = propagate(&s, Command { accel: 0.0, steering_rate: 0.0 });
        assert_eq!(o[idx::X], 0.7999999999999999, "the official first step lands on 0.7999999999999999");
    }

    #[test]
    fn steering_is_clipped() {
        let s = [0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let o = propagate(&s, Command { accel: 0.0, steering_rate: 100.0 });
        assert_eq!(o[idx::STEERING], FRAC_PI_3);
    }
}
