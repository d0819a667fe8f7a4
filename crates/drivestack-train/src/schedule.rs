//! The learning-rate schedule: linear warm-up over a ratio of the run, then a cosine decay to a floor (paper
//! preset: warm-up ratio 0.03, cosine; §4 implementation details).

use serde::{Deserialize, Serialize};

use crate::error::TrainError;

/// Warm-up then cosine decay, as a function of the spent fraction of the run's budget (steps, epochs or
/// wall-clock minutes), so that a time-budgeted run follows the same curve as a step-budgeted one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// Peak learning rate.
    pub lr: f64,
    /// Fraction of the run spent warming up linearly from 0 to `lr`.
    pub warmup_ratio: f64,
    /// The learning rate at the end of the run, as a fraction of `lr`.
    pub final_ratio: f64,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule { lr: 1e-4, warmup_ratio: 0.03, final_ratio: 0.0 }
    }
}

impl Schedule {
    /// The learning rate after `progress` ∈ [0, 1] of the run.
    pub fn at(&self, progress: f64) -> f64 {
        let p = progress.clamp(0.0, 1.0);
        if self.warmup_ratio > 0.0 && p < self.warmup_ratio {
            // The first step already moves (p = 0 would waste it).
            return self.lr * (p / self.warmup_ratio).max(1e-3);
        }
        let span = (1.0 - self.warmup_ratio).max(1e-12);
        let q = ((p - self.warmup_ratio) / span).clamp(0.0, 1.0);
        let floor = self.final_ratio.clamp(0.0, 1.0);
        self.lr * (floor + (1.0 - floor) * 0.5 * (1.0 + (std::f64::consts::PI * q).cos()))
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), TrainError> {
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(TrainError::setting("schedule.lr", self.lr, "a finite value > 0"));
        }
        if !(0.0..1.0).contains(&self.warmup_ratio) {
            return Err(TrainError::setting("schedule.warmup_ratio", self.warmup_ratio, "a value in [0, 1)"));
        }
        if !(0.0..=1.0).contains(&self.final_ratio) {
            return Err(TrainError::setting("schedule.final_ratio", self.final_ratio, "a value in [0, 1]"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_peaks_and_decays_to_the_floor() {
        let s = Schedule { lr: 1.0, warmup_ratio: 0.1, final_ratio: 0.1 };
        assert!((s.at(0.05) - 0.5).abs() < 1e-12);
        assert!((s.at(0.1) - 1.0).abs() < 1e-12);
        // Halfway through the decay: floor + (1 − floor)/2.
        assert!((s.at(0.55) - 0.55).abs() < 1e-12);
        assert!((s.at(1.0) - 0.1).abs() < 1e-12);
        assert!((s.at(7.0) - 0.1).abs() < 1e-12);
        assert!(s.at(0.0) > 0.0);
        let e = Schedule { lr: 1.0, warmup_ratio: 1.0, final_ratio: 0.0 }.validate().unwrap_err();
        assert!(matches!(e, TrainError::Setting { setting: "schedule.warmup_ratio", .. }), "{e:?}");
        assert_eq!(e.to_string(), "schedule.warmup_ratio is 1, expected a value in [0, 1)");
    }
}
