//! Fixed-time signal plans: phases with their green lane connectors and walkable crosswalks, each followed by
//! yellow and all-red, repeating with a per-intersection offset.

use drivestack_scene::{LightState, MapId};
use serde::{Deserialize, Serialize};

/// One phase of a signal plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalPhase {
    /// Lane connectors that are green (then yellow) in this phase, sorted. Left turns are permissive: they are
    /// green together with the opposing straight movements and must yield (see `GeneratedMap::conflicts`).
    pub green_connectors: Vec<MapId>,
    /// Crosswalks that pedestrians may start to walk during this phase's green, sorted: those crossing the arms
    /// whose traffic is red, i.e. parallel to the green road.
    pub walk_crosswalks: Vec<MapId>,
    pub green_s: f64,
    pub yellow_s: f64,
    pub all_red_s: f64,
}

impl SignalPhase {
    fn duration(&self) -> f64 {
        self.green_s + self.yellow_s + self.all_red_s
    }
}

/// The signal plan of one intersection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalPlan {
    pub intersection_id: MapId,
    /// The plan's clock is `t − offset_s`: at `t = offset_s` phase 0 turns green.
    pub offset_s: f64,
    /// Phases in order; phase 0 serves the arterial, phase 1 the cross street.
    pub phases: Vec<SignalPhase>,
}

/// Where in its cycle a plan is at some time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseClock {
    /// Index of the running phase.
    pub phase: usize,
    /// The running phase's light for its own connectors.
    pub state: LightState,
    /// Seconds since the phase began.
    pub elapsed_s: f64,
    /// Seconds until the light of the phase's own connectors next changes.
    pub remaining_s: f64,
}

impl SignalPlan {
    /// Length of one cycle.
    pub fn cycle_s(&self) -> f64 {
        self.phases.iter().map(SignalPhase::duration).sum()
    }

    /// The running phase at time `t` (seconds on the scenario clock).
    pub fn clock(&self, t: f64) -> PhaseClock {
        let cycle = self.cycle_s();
        let mut tau = if cycle > 0.0 { (t - self.offset_s).rem_euclid(cycle) } else { 0.0 };
        for (i, p) in self.phases.iter().enumerate() {
            if tau < p.duration() || i + 1 == self.phases.len() {
                let (state, remaining) = if tau < p.green_s {
                    (LightState::Green, p.green_s - tau)
                } else if tau < p.green_s + p.yellow_s {
                    (LightState::Yellow, p.green_s + p.yellow_s - tau)
                } else {
                    (LightState::Red, (p.duration() - tau).max(0.0))
                };
                return PhaseClock { phase: i, state, elapsed_s: tau, remaining_s: remaining };
            }
            tau -= p.duration();
        }
        PhaseClock { phase: 0, state: LightState::Red, elapsed_s: 0.0, remaining_s: 0.0 }
    }

    /// Index of the phase that serves a connector, if this plan controls it.
    pub fn phase_of(&self, connector_id: MapId) -> Option<usize> {
        self.phases.iter().position(|p| p.green_connectors.binary_search(&connector_id).is_ok())
    }

    /// The light of a lane connector at time `t`; `None` when this plan does not control it.
    pub fn state(&self, connector_id: MapId, t: f64) -> Option<LightState> {
        let own = self.phase_of(connector_id)?;
        let c = self.clock(t);
        Some(if c.phase == own { c.state } else { LightState::Red })
    }

    /// Whether a pedestrian may start crossing a crosswalk at time `t` (during the green of a phase that lists
    /// it); false for crosswalks this plan does not control.
    pub fn walk_allowed(&self, crosswalk_id: MapId, t: f64) -> bool {
        let c = self.clock(t);
        c.state == LightState::Green && self.phases[c.phase].walk_crosswalks.binary_search(&crosswalk_id).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> SignalPlan {
        let ph = |g: Vec<MapId>, w: Vec<MapId>, green| SignalPhase {
            green_connectors: g,
            walk_crosswalks: w,
            green_s: green,
            yellow_s: 4.0,
            all_red_s: 2.0,
        };
        SignalPlan {
            intersection_id: 1,
            offset_s: 10.0,
            phases: vec![ph(vec![5, 7], vec![9], 20.0), ph(vec![6], vec![8], 14.0)],
        }
    }

    #[test]
    fn cycle_with_offset() {
        let p = plan();
        assert_eq!(p.cycle_s(), 46.0);
        assert_eq!(p.state(5, 10.0), Some(LightState::Green));
        assert_eq!(p.state(6, 10.0), Some(LightState::Red));
        assert_eq!(p.state(5, 31.0), Some(LightState::Yellow));
        assert_eq!(p.state(5, 35.0), Some(LightState::Red), "all red");
        assert_eq!(p.state(6, 35.0), Some(LightState::Red), "all red");
        assert_eq!(p.state(6, 36.0), Some(LightState::Green));
        assert_eq!(p.state(6, 36.0 - 46.0), Some(LightState::Green), "negative times wrap");
        assert_eq!(p.state(99, 0.0), None);
        assert!(p.walk_allowed(9, 12.0) && !p.walk_allowed(8, 12.0));
        assert!(!p.walk_allowed(9, 31.0), "no new walkers during yellow");
        let c = p.clock(40.0);
        assert_eq!((c.phase, c.state), (1, LightState::Green));
        assert!((c.remaining_s - 10.0).abs() < 1e-9);
    }
}
