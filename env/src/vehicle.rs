//! Vehicle parameters. The default is nuPlan's ego, a Chrysler Pacifica.

use serde::{Deserialize, Serialize};

/// Geometry of the ego vehicle. All poses of the ego are at the rear axle; the box centre
/// lies `rear_axle_to_center` ahead of it along the heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleParameters {
    /// Width [m].
    pub width: f64,
    /// Rear axle to front bumper [m].
    pub front_length: f64,
    /// Rear axle to rear bumper [m].
    pub rear_length: f64,
    /// Wheel base L [m].
    pub wheel_base: f64,
    /// Rear axle to the box centre d [m].
    pub rear_axle_to_center: f64,
    /// Rear axle to the centre of gravity [m].
    pub cog_position_from_rear_axle: f64,
    /// Height [m].
    pub height: f64,
}

impl VehicleParameters {
    /// nuPlan's Chrysler Pacifica (`get_pacifica_parameters`).
    pub const fn pacifica() -> Self {
        Self {
            width: 1.1485 * 2.0,
            front_length: 4.049,
            rear_length: 1.127,
            wheel_base: 3.089,
            rear_axle_to_center: 1.461,
            cog_position_from_rear_axle: 1.67,
            height: 1.777,
        }
    }

    /// Overall length, front to rear bumper [m].
    pub fn length(&self) -> f64 {
        self.front_length + self.rear_length
    }
}

impl Default for VehicleParameters {
    fn default() -> Self {
        Self::pacifica()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacifica_matches_nuplan() {
        let v = VehicleParameters::pacifica();
        assert!((v.width - 2.297).abs() < 1e-12);
        assert!((v.length() - 5.176).abs() < 1e-12);
        assert_eq!(v.wheel_base, 3.089);
        assert_eq!(v.rear_axle_to_center, 1.461);
    }
}
