//! nuPlan's kinematic bicycle model (`KinematicBicycleModel`), with its update order and quirks.

use super::{Command, MotionModel};
use crate::geometry::wrap_angle;
use crate::state::{us_to_s, EgoState};
use crate::vehicle::VehicleParameters;
use serde::{Deserialize, Serialize};

/// Parameters of the kinematic bicycle; the defaults are nuPlan's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KinematicBicycleParams {
    /// Wheel base L [m].
    pub wheel_base: f64,
    /// Steering angle bound [rad] (pi/3).
    pub max_steering_angle: f64,
    /// Time constant of the acceleration low-pass [s] (0.2).
    pub accel_time_constant: f64,
    /// Time constant of the steering low-pass [s] (0.05).
    pub steering_time_constant: f64,
}

impl Default for KinematicBicycleParams {
    fn default() -> Self {
        Self {
            wheel_base: VehicleParameters::pacifica().wheel_base,
            max_steering_angle: std::f64::consts::FRAC_PI_3,
            accel_time_constant: 0.2,
            steering_time_constant: 0.05,
        }
    }
}

/// nuPlan's kinematic bicycle at the rear axle.
///
/// One step of `dt`: the commands pass first-order low-passes (`a_f`, `delta_f`), the pose
/// is integrated with forward Euler from the OLD speed and steering angle, the speed with
/// `a_f`, and the steering angle with the filtered rate, then clipped. Speed is never
/// clamped (it may go negative), `vy` is forced to 0 and the stored steering rate is the
/// unclipped filtered one, all as in nuPlan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KinematicBicycle {
    /// The model's parameters.
    pub params: KinematicBicycleParams,
}

impl KinematicBicycle {
    /// A model with the given parameters.
    pub fn new(params: KinematicBicycleParams) -> Self {
        Self { params }
    }
}

/// The command low-pass shared by the bicycle models: returns (filtered acceleration,
/// filtered steering rate), given the current acceleration and steering angle.
#[inline]
pub(super) fn filter_command(
    accel: f64,
    steering_angle: f64,
    command: Command,
    dt: f64,
    accel_time_constant: f64,
    steering_time_constant: f64,
) -> (f64, f64) {
    let ideal_steering = dt * command.steering_rate + steering_angle;
    let accel_f = dt / (dt + accel_time_constant) * (command.accel - accel) + accel;
    let steering_f =
        dt / (dt + steering_time_constant) * (ideal_steering - steering_angle) + steering_angle;
    (accel_f, (steering_f - steering_angle) / dt)
}

impl MotionModel for KinematicBicycle {
    fn propagate(&self, state: &EgoState, command: Command, dt_us: i64) -> EgoState {
        let p = &self.params;
        let dt = us_to_s(dt_us);
        let (accel_f, steering_rate_f) = filter_command(
            state.ax,
            state.steering_angle,
            command,
            dt,
            p.accel_time_constant,
            p.steering_time_constant,
        );
        let v = state.vx;
        let (s, c) = state.heading.sin_cos();
        let yaw_dot = v * state.steering_angle.tan() / p.wheel_base;
        let vx_next = v + accel_f * dt;
        let steering_next = (state.steering_angle + steering_rate_f * dt)
            .clamp(-p.max_steering_angle, p.max_steering_angle);
        let yaw_rate_next = vx_next * steering_next.tan() / p.wheel_base;
        EgoState {
            time_us: state.time_us + dt_us,
            x: state.x + v * c * dt,
            y: state.y + v * s * dt,
            heading: wrap_angle(state.heading + yaw_dot * dt),
            vx: vx_next,
            vy: 0.0,
            ax: accel_f,
            ay: 0.0,
            steering_angle: steering_next,
            steering_rate: steering_rate_f,
            yaw_rate: yaw_rate_next,
            yaw_accel: (yaw_rate_next - state.yaw_rate) / dt,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DT: i64 = 100_000;

    fn moving(v: f64, steer: f64) -> EgoState {
        EgoState {
            vx: v,
            steering_angle: steer,
            ..Default::default()
        }
    }

    #[test]
    fn one_step_by_hand() {
        // a_f = 0.1/0.3 * 3 = 1; steering target 0.1*0.5 = 0.05, filtered 0.1/0.15*0.05.
        let m = KinematicBicycle::default();
        let s0 = moving(10.0, 0.0);
        let s1 = m.propagate(&s0, Command::new(3.0, 0.5), DT);
        let dt = us_to_s(DT);
        assert!((s1.ax - dt / (dt + 0.2) * 3.0).abs() < 1e-12);
        assert!((s1.vx - (10.0 + s1.ax * dt)).abs() < 1e-12);
        assert!((s1.x - 10.0 * dt).abs() < 1e-12);
        assert_eq!(s1.heading, 0.0); // old steering angle 0 -> no yaw this step
        let steer = dt / (dt + 0.05) * (dt * 0.5);
        assert!((s1.steering_angle - steer).abs() < 1e-12);
        assert!((s1.yaw_rate - s1.vx * steer.tan() / 3.089).abs() < 1e-12);
        assert_eq!(s1.time_us, DT);
    }

    #[test]
    fn speed_may_go_negative() {
        let m = KinematicBicycle::default();
        let mut s = moving(0.1, 0.0);
        for _ in 0..20 {
            s = m.propagate(&s, Command::new(-3.0, 0.0), DT);
        }
        assert!(s.vx < -1.0, "{}", s.vx);
    }

    #[test]
    fn initial_lateral_velocity_is_dropped() {
        let m = KinematicBicycle::default();
        let s0 = EgoState {
            vy: 1.0,
            ..moving(5.0, 0.0)
        };
        assert_eq!(m.propagate(&s0, Command::default(), DT).vy, 0.0);
    }

    proptest! {
        #[test]
        fn zero_input_keeps_speed(v in -20.0f64..30.0, steer in -1.0f64..1.0, heading in -3.1f64..3.1) {
            let m = KinematicBicycle::default();
            let s0 = EgoState { heading, ..moving(v, steer) };
            let s1 = m.propagate(&s0, Command::default(), DT);
            prop_assert_eq!(s1.vx, v);
            prop_assert_eq!(s1.ax, 0.0);
            // zero steering rate command keeps the steering angle
            prop_assert!((s1.steering_angle - steer).abs() < 1e-15);
            // distance travelled is exactly |v| dt
            let d = (s1.x - s0.x).hypot(s1.y - s0.y);
            prop_assert!((d - v.abs() * us_to_s(DT)).abs() < 1e-9);
        }

        #[test]
        fn steering_is_clipped(rate in -100.0f64..100.0, steer in -1.0f64..1.0) {
            let m = KinematicBicycle::default();
            let s1 = m.propagate(&moving(5.0, steer), Command::new(0.0, rate), DT);
            prop_assert!(s1.steering_angle.abs() <= std::f64::consts::FRAC_PI_3 + 1e-15);
            // the stored rate is the filtered, unclipped one
            let dt = us_to_s(DT);
            prop_assert!((s1.steering_rate - dt / (dt + 0.05) * rate).abs() < 1e-9 * rate.abs().max(1.0));
        }

        #[test]
        fn heading_stays_wrapped(v in 0.0f64..30.0, steer in -1.0f64..1.0, heading in -std::f64::consts::PI..std::f64::consts::PI) {
            let m = KinematicBicycle::default();
            let s1 = m.propagate(&EgoState { heading, ..moving(v, steer) }, Command::default(), DT);
            prop_assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&s1.heading));
        }
    }
}
