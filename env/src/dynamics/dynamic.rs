//! A dynamic single-track ("bicycle") model with linear tire forces, for studying trackers on
//! a vehicle that is not the kinematic model they were tuned for.
//!
//! State at the centre of gravity (CoG, `lr` ahead of the rear axle, `lf = L - lr` behind
//! the front axle): longitudinal speed `vx`, lateral speed `vy`, yaw rate `w`.
//!
//! ```text
//! alpha_f = delta - atan((vy + lf w) / vx)        alpha_r = -atan((vy - lr w) / vx)
//! F_f = C_f alpha_f                                F_r = C_r alpha_r
//! vy' = (F_f cos(delta) + F_r) / m - vx w          w'  = (lf F_f cos(delta) - lr F_r) / I_z
//! vx' = a_f                                        delta' = filtered steering rate
//! ```
//!
//! The commands pass the same first-order low-passes as nuPlan's kinematic bicycle (0.2 s on
//! acceleration, 0.05 s on steering). The tire model is singular at standstill, so below
//! `blend_speed_high` the lateral states are blended with the kinematic bicycle: with
//! `lambda = clamp((vx - v_low) / (v_high - v_low), 0, 1)`,
//! `w' = lambda w'_dyn + (1 - lambda) (w_kin - w) / tau_blend` (and likewise `vy`, with
//! `w_kin = vx tan(delta) / L`, `vy_kin = lr w_kin`), so that at low speed the model relaxes
//! onto the kinematic bicycle and stops cleanly. Reversing (`vx < 0`) is kinematic. Each step
//! is integrated with `substeps` forward-Euler substeps (the lateral modes are stiff:
//! eigenvalues around `(C_f + C_r) / (m vx)`, 50 1/s at 2 m/s).
//!
//! Defaults for a Pacifica-like minivan: mass 2100 kg (Pacifica curb weight 1,960-2,240 kg
//! plus sensors), yaw inertia `m lf lr` = 4977 kg m^2 (the usual `I_z ~ m a b`
//! approximation), cornering stiffness 100 kN/rad front and 120 kN/rad rear per axle
//! (typical passenger-car values, about 9-13 N/rad per newton of axle load), which gives
//! an understeer gradient of `m / L (lr / C_f - lf / C_r)` = 1.9 deg/g, in the 1-4 deg/g
//! range of production cars.

use super::kinematic::filter_command;
use super::{Command, MotionModel};
use crate::geometry::wrap_angle;
use crate::state::{us_to_s, EgoState};
use crate::vehicle::VehicleParameters;
use serde::{Deserialize, Serialize};

/// Parameters of the dynamic bicycle (see the module documentation for the equations).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DynamicBicycleParams {
    /// Wheel base L [m].
    pub wheel_base: f64,
    /// Rear axle to centre of gravity lr [m].
    pub cog_from_rear_axle: f64,
    /// Mass [kg].
    pub mass: f64,
    /// Yaw moment of inertia [kg m^2].
    pub yaw_inertia: f64,
    /// Front axle cornering stiffness [N/rad].
    pub cornering_stiffness_front: f64,
    /// Rear axle cornering stiffness [N/rad].
    pub cornering_stiffness_rear: f64,
    /// Steering angle bound [rad].
    pub max_steering_angle: f64,
    /// Acceleration low-pass time constant [s].
    pub accel_time_constant: f64,
    /// Steering low-pass time constant [s].
    pub steering_time_constant: f64,
    /// Below this speed the lateral dynamics are fully kinematic [m/s].
    pub blend_speed_low: f64,
    /// Above this speed the lateral dynamics are fully dynamic [m/s].
    pub blend_speed_high: f64,
    /// Relaxation time onto the kinematic lateral states in the blend region [s].
    pub blend_time_constant: f64,
    /// Euler substeps per step.
    pub substeps: u32,
}

impl Default for DynamicBicycleParams {
    fn default() -> Self {
        let v = VehicleParameters::pacifica();
        let mass = 2100.0;
        let lr = v.cog_position_from_rear_axle;
        let lf = v.wheel_base - lr;
        Self {
            wheel_base: v.wheel_base,
            cog_from_rear_axle: lr,
            mass,
            yaw_inertia: mass * lf * lr,
            cornering_stiffness_front: 100_000.0,
            cornering_stiffness_rear: 120_000.0,
            max_steering_angle: std::f64::consts::FRAC_PI_3,
            accel_time_constant: 0.2,
            steering_time_constant: 0.05,
            blend_speed_low: 2.0,
            blend_speed_high: 5.0,
            blend_time_constant: 0.05,
            substeps: 10,
        }
    }
}

impl DynamicBicycleParams {
    /// Understeer gradient `m / L (lr / C_f - lf / C_r)` [rad per m/s^2].
    pub fn understeer_gradient(&self) -> f64 {
        let lr = self.cog_from_rear_axle;
        let lf = self.wheel_base - lr;
        self.mass / self.wheel_base
            * (lr / self.cornering_stiffness_front - lf / self.cornering_stiffness_rear)
    }
}

/// The dynamic single-track bicycle (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DynamicBicycle {
    /// The model's parameters.
    pub params: DynamicBicycleParams,
}

impl DynamicBicycle {
    /// A model with the given parameters.
    pub fn new(params: DynamicBicycleParams) -> Self {
        Self { params }
    }
}

impl MotionModel for DynamicBicycle {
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
        let lr = p.cog_from_rear_axle;
        let lf = p.wheel_base - lr;
        let n = p.substeps.max(1);
        let h = dt / n as f64;

        let (mut x, mut y, mut heading) = (state.x, state.y, state.heading);
        let mut vx = state.vx;
        let mut w = state.yaw_rate;
        let mut vy = state.vy + lr * w; // CoG lateral velocity
        let mut delta = state.steering_angle;
        let vy_rear_old = state.vy;

        for _ in 0..n {
            let lambda = if vx <= 0.0 {
                0.0
            } else {
                ((vx - p.blend_speed_low) / (p.blend_speed_high - p.blend_speed_low))
                    .clamp(0.0, 1.0)
            };
            let w_kin = vx * delta.tan() / p.wheel_base;
            let vy_kin = lr * w_kin;
            let mut vy_dot = (1.0 - lambda) * (vy_kin - vy) / p.blend_time_constant;
            let mut w_dot = (1.0 - lambda) * (w_kin - w) / p.blend_time_constant;
            if lambda > 0.0 {
                let alpha_f = delta - ((vy + lf * w) / vx).atan();
                let alpha_r = -((vy - lr * w) / vx).atan();
                let f_f = p.cornering_stiffness_front * alpha_f;
                let f_r = p.cornering_stiffness_rear * alpha_r;
                let cd = delta.cos();
                vy_dot += lambda * ((f_f * cd + f_r) / p.mass - vx * w);
                w_dot += lambda * ((lf * f_f * cd - lr * f_r) / p.yaw_inertia);
            }
            let vy_rear = vy - lr * w;
            let (s, c) = heading.sin_cos();
            x += (vx * c - vy_rear * s) * h;
            y += (vx * s + vy_rear * c) * h;
            heading += w * h;
            vx += accel_f * h;
            vy += vy_dot * h;
            w += w_dot * h;
            delta =
                (delta + steering_rate_f * h).clamp(-p.max_steering_angle, p.max_steering_angle);
        }
        let vy_rear = vy - lr * w;
        EgoState {
            time_us: state.time_us + dt_us,
            x,
            y,
            heading: wrap_angle(heading),
            vx,
            vy: vy_rear,
            ax: accel_f,
            ay: (vy_rear - vy_rear_old) / dt + vx * w,
            steering_angle: delta,
            steering_rate: steering_rate_f,
            yaw_rate: w,
            yaw_accel: (w - state.yaw_rate) / dt,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::KinematicBicycle;

    const DT: i64 = 100_000;

    fn run(model: &dyn MotionModel, s0: EgoState, cmd: Command, steps: usize) -> EgoState {
        let mut s = s0;
        for _ in 0..steps {
            s = model.propagate(&s, cmd, DT);
        }
        s
    }

    fn cruising(v: f64, steer: f64) -> EgoState {
        EgoState {
            vx: v,
            steering_angle: steer,
            ..Default::default()
        }
    }

    #[test]
    fn defaults_understeer_mildly() {
        let k = DynamicBicycleParams::default().understeer_gradient() * 9.81;
        let deg_per_g = k.to_degrees();
        assert!((1.0..4.0).contains(&deg_per_g), "{deg_per_g}");
    }

    #[test]
    fn steady_state_yaw_rate_matches_the_understeer_formula() {
        // Steady-state cornering: w = v delta / (L + K v^2).
        let m = DynamicBicycle::default();
        let (v, delta) = (15.0, 0.03);
        let s = run(&m, cruising(v, delta), Command::default(), 100);
        let k = m.params.understeer_gradient();
        let expect = v * delta / (m.params.wheel_base + k * v * v);
        assert!(
            (s.yaw_rate - expect).abs() / expect < 0.02,
            "{} vs {expect}",
            s.yaw_rate
        );
        // understeer: less yaw than the kinematic bicycle
        assert!(s.yaw_rate < v * delta.tan() / m.params.wheel_base);
        assert!((s.ay - v * s.yaw_rate).abs() < 0.05 * s.ay.abs());
    }

    #[test]
    fn low_speed_relaxes_to_the_kinematic_bicycle() {
        let d = DynamicBicycle::default();
        let k = KinematicBicycle::default();
        let s0 = cruising(1.0, 0.2);
        let sd = run(&d, s0, Command::default(), 30);
        let sk = run(&k, s0, Command::default(), 30);
        assert!(
            (sd.yaw_rate - sk.yaw_rate).abs() < 1e-6,
            "{} {}",
            sd.yaw_rate,
            sk.yaw_rate
        );
        assert!((sd.x - sk.x).hypot(sd.y - sk.y) < 0.1);
    }

    #[test]
    fn stops_cleanly_when_braking() {
        let d = DynamicBicycle::default();
        let mut s = cruising(8.0, 0.1);
        for _ in 0..200 {
            let cmd = Command::new((-2.0 * s.vx).max(-3.0), 0.0);
            s = d.propagate(&s, cmd, DT);
            assert!(s.is_finite());
        }
        assert!(s.vx.abs() < 0.05, "{}", s.vx);
        assert!(s.yaw_rate.abs() < 0.2 && s.vy.abs() < 0.2);
    }

    #[test]
    fn straight_line_has_no_lateral_motion() {
        let d = DynamicBicycle::default();
        let s = run(&d, cruising(20.0, 0.0), Command::new(1.0, 0.0), 50);
        assert_eq!(s.y, 0.0);
        assert_eq!(s.yaw_rate, 0.0);
        assert!(s.vx > 20.0);
    }
}
