//! The 11-float ego state array of the PDM simulator (`StateIndex`, PDMS.md §2) and the time grid.

/// One ego state: `[x, y, heading, vx, vy, ax, ay, steering, steering_rate, yaw_rate, yaw_accel]`; rear-axle
/// pose in the global frame, velocity and acceleration in the body frame.
pub type State = [f64; 11];

/// Column indices of [`State`] (navsim `StateIndex`).
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const HEADING: usize = 2;
    pub const VX: usize = 3;
    pub const VY: usize = 4;
    pub const AX: usize = 5;
    pub const AY: usize = 6;
    pub const STEERING: usize = 7;
    pub const STEERING_RATE: usize = 8;
    pub const YAW_RATE: usize = 9;
    pub const YAW_ACCEL: usize = 10;
}

/// Simulated / reference states per proposal: t = 0 … 4.0 s at 0.1 s (PDMS.md §0).
pub const NUM_STATES: usize = 41;
/// The scorer's step (`proposal_sampling.interval_length`).
pub const DT: f64 = 0.1;

/// The initial ego state array of a metric cache (`ego_status_to_ego_state`: steering, yaw rate and yaw
/// acceleration 0).
pub fn initial_state(ego: &crate::cache::EgoState) -> State {
    [ego.x, ego.y, ego.heading, ego.vx, ego.vy, ego.ax, ego.ay, 0.0, 0.0, 0.0, 0.0]
}
