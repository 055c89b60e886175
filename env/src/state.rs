//! The ego state, kept at the rear axle as in nuPlan, with its derived box-centre quantities.

use crate::geometry::Pose;
use serde::{Deserialize, Serialize};

/// Converts integer microseconds to seconds the way nuPlan's `TimePoint.time_s` does
/// (`time_us * 1e-6`, so 100000 us is 0.09999999999999999 s).
#[inline]
pub fn us_to_s(time_us: i64) -> f64 {
    time_us as f64 * 1e-6
}

/// Converts seconds to the nearest integer microsecond.
#[inline]
pub fn s_to_us(time_s: f64) -> i64 {
    (time_s * 1e6).round() as i64
}

/// Full ego state at the rear axle. Velocities and accelerations are in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EgoState {
    /// Time [us].
    pub time_us: i64,
    /// Rear-axle x [m].
    pub x: f64,
    /// Rear-axle y [m].
    pub y: f64,
    /// Heading [rad], in `[-pi, pi)`.
    pub heading: f64,
    /// Longitudinal rear-axle velocity [m/s].
    pub vx: f64,
    /// Lateral rear-axle velocity [m/s] (0 in the kinematic bicycle).
    pub vy: f64,
    /// Longitudinal rear-axle acceleration [m/s^2].
    pub ax: f64,
    /// Lateral rear-axle acceleration [m/s^2].
    pub ay: f64,
    /// Front tire steering angle [rad].
    pub steering_angle: f64,
    /// Steering angle rate [rad/s].
    pub steering_rate: f64,
    /// Yaw rate [rad/s].
    pub yaw_rate: f64,
    /// Yaw acceleration [rad/s^2].
    pub yaw_accel: f64,
}

impl EgoState {
    /// Time [s] (`time_us * 1e-6`).
    #[inline]
    pub fn time_s(&self) -> f64 {
        us_to_s(self.time_us)
    }

    /// The rear-axle pose.
    #[inline]
    pub fn rear_axle(&self) -> Pose {
        Pose::new(self.x, self.y, self.heading)
    }

    /// The box-centre pose: the rear axle moved `rear_axle_to_center` along the heading.
    #[inline]
    pub fn center(&self, rear_axle_to_center: f64) -> Pose {
        self.rear_axle().forward(rear_axle_to_center)
    }

    /// Speed: the norm of the rear-axle velocity.
    #[inline]
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }

    /// Body-frame acceleration of the box centre as nuPlan derives it:
    /// x = ax + d yaw_rate^2 + d yaw_accel, y = ay (nuPlan adds both terms to x).
    #[inline]
    pub fn center_acceleration(&self, rear_axle_to_center: f64) -> (f64, f64) {
        let d = rear_axle_to_center;
        (
            self.ax + d * self.yaw_rate * self.yaw_rate + d * self.yaw_accel,
            self.ay,
        )
    }

    /// True when every float field is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.x,
            self.y,
            self.heading,
            self.vx,
            self.vy,
            self.ax,
            self.ay,
            self.steering_angle,
            self.steering_rate,
            self.yaw_rate,
            self.yaw_accel,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_conversion_matches_nuplan() {
        assert_eq!(us_to_s(100_000), 0.09999999999999999);
        assert_eq!(s_to_us(0.1), 100_000);
        assert_eq!(s_to_us(us_to_s(123_456_789)), 123_456_789);
    }

    #[test]
    fn derived_centre_quantities() {
        let s = EgoState {
            x: 1.0,
            y: 0.0,
            heading: std::f64::consts::FRAC_PI_2,
            vx: 3.0,
            vy: 0.0,
            ax: 0.5,
            yaw_rate: 0.2,
            yaw_accel: 0.1,
            ..Default::default()
        };
        let c = s.center(1.461);
        assert!((c.x - 1.0).abs() < 1e-12 && (c.y - 1.461).abs() < 1e-12);
        let (ax, ay) = s.center_acceleration(1.461);
        assert!((ax - (0.5 + 1.461 * 0.04 + 1.461 * 0.1)).abs() < 1e-12);
        assert_eq!(ay, 0.0);
        assert_eq!(s.speed(), 3.0);
    }
}
