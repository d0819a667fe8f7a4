//! The ego vehicle: nuPlan's Chrysler Pacifica parameters (`get_pacifica_parameters`), the one place they live.

use crate::geom::{OrientedBox, Pose2};

/// Ego vehicle dimensions, in metres (spec: PDMS.md §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParameters {
    pub width: f64,
    /// Rear axle → front bumper.
    pub front_length: f64,
    /// Rear axle → rear bumper.
    pub rear_length: f64,
    pub wheel_base: f64,
    pub cog_position_from_rear_axle: f64,
    pub height: f64,
}

/// nuPlan's Pacifica: width 2.297, front 4.049, rear 1.127, wheel base 3.089, height 1.777.
pub const PACIFICA: VehicleParameters = VehicleParameters {
    width: 1.1485 * 2.0,
    front_length: 4.049,
    rear_length: 1.127,
    wheel_base: 3.089,
    cog_position_from_rear_axle: 1.67,
    height: 1.777,
};

impl VehicleParameters {
    pub fn length(&self) -> f64 {
        self.front_length + self.rear_length
    }
    /// Distance from the rear axle forward to the box centre (1.461 m for the Pacifica).
    pub fn rear_axle_to_center(&self) -> f64 {
        self.length() / 2.0 - self.rear_length
    }
    /// The footprint box of a rear-axle pose.
    pub fn footprint(&self, rear_axle: Pose2) -> OrientedBox {
        OrientedBox::new(rear_axle.advance(self.rear_axle_to_center()), self.length(), self.width)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacifica_numbers() {
        assert!((PACIFICA.length() - 5.176).abs() < 1e-12);
        assert!((PACIFICA.rear_axle_to_center() - 1.461).abs() < 1e-12);
        let fp = PACIFICA.footprint(Pose2::IDENTITY);
        assert!((fp.corners()[0].x - 4.049).abs() < 1e-12);
    }
}
