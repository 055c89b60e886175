//! nuPlan's iLQR tracker (`ILQRTracker` + `ILQRSolver`), with the iteration cap as the only
//! stopping rule besides convergence (nuPlan's wall-clock limit is left out, so results are
//! deterministic).
//!
//! State z = [x, y, heading, v, delta], input u = [a, steering rate], Euler-discretised
//! kinematic bicycle at 0.2 s with input clipping and steering-angle clipping inside the
//! dynamics; quadratic tracking cost with trust-region terms; warm start from the profile
//! fits of the reference poses with feedback on the first input.

use super::fit::{FitPenalties, ProfileFit};
use super::{require_positive, TrackError, Tracker};
use crate::dynamics::Command;
use crate::geometry::{wrap_angle, Pose};
use crate::state::EgoState;
use crate::trajectory::Trajectory;
use crate::vehicle::VehicleParameters;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

type V5 = SVector<f64, 5>;
type V2 = SVector<f64, 2>;
type M5 = SMatrix<f64, 5, 5>;
type M2 = SMatrix<f64, 2, 2>;
type M25 = SMatrix<f64, 2, 5>;
type M52 = SMatrix<f64, 5, 2>;

/// Warm-start parameters; the defaults are nuPlan's `ilqr_tracker.yaml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IlqrWarmStartParams {
    /// Gain on the initial velocity error for the first acceleration.
    pub k_velocity_error_feedback: f64,
    /// Gain on the steering angle error for the first steering rate.
    pub k_steering_angle_error_feedback: f64,
    /// Lookahead distance used to combine lateral and heading error [m].
    pub lookahead_distance_lateral_error: f64,
    /// Gain on the combined lateral error.
    pub k_lateral_error: f64,
    /// Penalties of the warm-start profile fits.
    pub fit: FitPenalties,
}

impl Default for IlqrWarmStartParams {
    fn default() -> Self {
        Self {
            k_velocity_error_feedback: 0.5,
            k_steering_angle_error_feedback: 0.05,
            lookahead_distance_lateral_error: 15.0,
            k_lateral_error: 0.1,
            fit: FitPenalties::default(),
        }
    }
}

/// Parameters of the iLQR tracker; the defaults are nuPlan's `ilqr_tracker.yaml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IlqrParams {
    /// Horizon in steps of `discretization_time`.
    pub n_horizon: usize,
    /// Step of the solver's model [s].
    pub discretization_time: f64,
    /// Diagonal of the state cost on [x, y, heading, v, delta].
    pub state_cost: [f64; 5],
    /// Diagonal of the input cost on [a, steering rate].
    pub input_cost: [f64; 2],
    /// Diagonal of the state trust-region cost.
    pub state_trust_region: [f64; 5],
    /// Diagonal of the input trust-region cost.
    pub input_trust_region: [f64; 2],
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop when the norm of the input update falls below this.
    pub convergence_threshold: f64,
    /// Bound on |a| [m/s^2].
    pub max_acceleration: f64,
    /// Bound on |delta| [rad].
    pub max_steering_angle: f64,
    /// Bound on |steering rate| [rad/s].
    pub max_steering_rate: f64,
    /// Speeds closer to 0 than this are linearised at this speed [m/s].
    pub min_velocity_linearization: f64,
    /// Wheel base [m].
    pub wheel_base: f64,
    /// Warm-start parameters.
    pub warm_start: IlqrWarmStartParams,
}

impl Default for IlqrParams {
    fn default() -> Self {
        Self {
            n_horizon: 40,
            discretization_time: 0.2,
            state_cost: [1.0, 1.0, 10.0, 0.0, 0.0],
            input_cost: [1.0, 10.0],
            state_trust_region: [1.0; 5],
            input_trust_region: [1.0; 2],
            max_iterations: 20,
            convergence_threshold: 1e-6,
            max_acceleration: 3.0,
            // nuPlan's value (7.6e-7 below pi/3), kept for conformance.
            #[allow(clippy::approx_constant)]
            max_steering_angle: 1.047197,
            max_steering_rate: 0.5,
            min_velocity_linearization: 0.01,
            wheel_base: VehicleParameters::pacifica().wheel_base,
            warm_start: IlqrWarmStartParams::default(),
        }
    }
}

/// nuPlan's iLQR tracker. Holds reusable buffers: no allocation per call once warm.
#[derive(Debug, Clone)]
pub struct IlqrTracker {
    params: IlqrParams,
    q: M5,
    r: M2,
    q_tr: M5,
    r_tr: M2,
    b: M52,
    reference: Vec<V5>,
    ref_poses: Vec<Pose>,
    fit: ProfileFit,
    states: Vec<V5>,
    inputs: Vec<V2>,
    jacobians: Vec<M5>,
    next_inputs: Vec<V2>,
    gains: Vec<M25>,
    feedforward: Vec<V2>,
}

impl IlqrTracker {
    /// A tracker with the given parameters.
    pub fn new(params: IlqrParams) -> Result<Self, TrackError> {
        require_positive("discretization_time", params.discretization_time)?;
        require_positive("n_horizon", params.n_horizon as f64)?;
        require_positive("max_iterations", params.max_iterations as f64)?;
        require_positive("max_acceleration", params.max_acceleration)?;
        require_positive("max_steering_rate", params.max_steering_rate)?;
        require_positive(
            "min_velocity_linearization",
            params.min_velocity_linearization,
        )?;
        require_positive("wheel_base", params.wheel_base)?;
        require_positive("max_steering_angle", params.max_steering_angle)?;
        if params.max_steering_angle >= std::f64::consts::FRAC_PI_2 {
            return Err(TrackError::BadParameter {
                name: "max_steering_angle",
                value: params.max_steering_angle,
                expected: "less than pi/2",
            });
        }
        for (i, &v) in params.input_cost.iter().enumerate() {
            require_positive(["input_cost[0]", "input_cost[1]"][i], v)?;
        }
        for &v in params.state_cost.iter() {
            if v.is_nan() || v < 0.0 {
                return Err(TrackError::BadParameter {
                    name: "state_cost",
                    value: v,
                    expected: "non-negative entries",
                });
            }
        }
        for &v in params
            .state_trust_region
            .iter()
            .chain(&params.input_trust_region)
        {
            require_positive("trust_region", v)?;
        }
        let dt = params.discretization_time;
        let mut b = M52::zeros();
        b[(3, 0)] = dt;
        b[(4, 1)] = dt;
        Ok(Self {
            q: M5::from_diagonal(&V5::from(params.state_cost)),
            r: M2::from_diagonal(&V2::from(params.input_cost)),
            q_tr: M5::from_diagonal(&V5::from(params.state_trust_region)),
            r_tr: M2::from_diagonal(&V2::from(params.input_trust_region)),
            b,
            params,
            reference: Vec::new(),
            ref_poses: Vec::new(),
            fit: ProfileFit::default(),
            states: Vec::new(),
            inputs: Vec::new(),
            jacobians: Vec::new(),
            next_inputs: Vec::new(),
            gains: Vec::new(),
            feedforward: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &IlqrParams {
        &self.params
    }

    /// One step of the constrained Euler bicycle: (next state, applied input, state Jacobian).
    fn dynamics(&self, z: &V5, u: &V2) -> (V5, V2, M5) {
        let p = &self.params;
        let dt = p.discretization_time;
        let l = p.wheel_base;
        let (heading, mut v, delta) = (z[2], z[3], z[4]);
        let mut u = V2::new(
            u[0].clamp(-p.max_acceleration, p.max_acceleration),
            u[1].clamp(-p.max_steering_rate, p.max_steering_rate),
        );
        let (s, c) = heading.sin_cos();
        let tan_d = delta.tan();
        let mut next = *z;
        next[0] += v * c * dt;
        next[1] += v * s * dt;
        next[2] = wrap_angle(next[2] + v * tan_d / l * dt);
        next[3] += u[0] * dt;
        let raw = next[4] + u[1] * dt;
        let sign = if raw >= 0.0 { 1.0 } else { -1.0 };
        let clipped = sign * raw.abs().min(p.max_steering_angle);
        u[1] = (clipped - delta) / dt;
        next[4] = clipped;

        if -p.min_velocity_linearization <= v && v <= p.min_velocity_linearization {
            v = if v >= 0.0 { 1.0 } else { -1.0 } * p.min_velocity_linearization;
        }
        let mut a = M5::identity();
        a[(0, 2)] = -v * s * dt;
        a[(0, 3)] = c * dt;
        a[(1, 2)] = v * c * dt;
        a[(1, 3)] = s * dt;
        a[(2, 3)] = tan_d / l * dt;
        a[(2, 4)] = v * dt / (l * delta.cos().powi(2));
        (next, u, a)
    }

    /// Rolls `inputs` out from `z0`, replacing `inputs` by the applied (clipped) inputs.
    fn forward(&mut self, z0: &V5) -> Result<(), TrackError> {
        self.states.clear();
        self.jacobians.clear();
        self.states.push(*z0);
        for k in 0..self.inputs.len() {
            let z = self.states[k];
            if z[4].abs() >= std::f64::consts::FRAC_PI_2 {
                return Err(TrackError::Solver {
                    tracker: "ilqr",
                    reason: format!("steering angle {} is at or beyond pi/2", z[4]),
                });
            }
            let (next, u, a) = self.dynamics(&z, &self.inputs[k]);
            self.states.push(next);
            self.inputs[k] = u;
            self.jacobians.push(a);
        }
        Ok(())
    }

    fn backward(&mut self) {
        let n = self.inputs.len();
        let (q, r, q_tr, r_tr, b) = (self.q, self.r, self.q_tr, self.r_tr, self.b);
        let error = |z: &V5, zr: &V5| {
            let mut e = z - zr;
            e[2] = wrap_angle(e[2]);
            e
        };
        let mut p = q + q_tr;
        let mut rho = q * error(&self.states[n], &self.reference[n]);
        self.gains.clear();
        self.gains.resize(n, M25::zeros());
        self.feedforward.clear();
        self.feedforward.resize(n, V2::zeros());
        let bt = b.transpose();
        for i in (0..n).rev() {
            let a = &self.jacobians[i];
            let u = &self.inputs[i];
            let e = error(&self.states[i], &self.reference[i]);
            let btp = bt * p;
            let inv = invert2(&(r + r_tr + btp * b));
            let k = -inv * btp * a;
            let kff = -inv * (r * u + bt * rho);
            let a_cl = a + b * k;
            let kt = k.transpose();
            let a_cl_t_p = a_cl.transpose() * p;
            let p_prior = q + q_tr + kt * r * k + kt * r_tr * k + a_cl_t_p * a_cl;
            let rho_prior = q * e
                + kt * r * (kff + u)
                + kt * r_tr * kff
                + a_cl_t_p * b * kff
                + a_cl.transpose() * rho;
            p = p_prior;
            rho = rho_prior;
            self.gains[i] = k;
            self.feedforward[i] = kff;
        }
    }

    /// Applies the LQR policy around the current iterate; returns the norm of the input change.
    fn update_inputs(&mut self) -> f64 {
        self.next_inputs.clear();
        let mut dz = V5::zeros();
        let mut norm2 = 0.0;
        for k in 0..self.inputs.len() {
            let du = self.gains[k] * dz + self.feedforward[k];
            let u = self.inputs[k] + du;
            let z = self.states[k] + dz;
            let (next, _, _) = self.dynamics(&z, &u);
            dz = next - self.states[k + 1];
            dz[2] = wrap_angle(dz[2]);
            norm2 += (u - self.inputs[k]).norm_squared();
            self.next_inputs.push(u);
        }
        norm2.sqrt()
    }

    fn warm_start(&mut self, z0: &V5) -> Result<(), TrackError> {
        let p = self.params;
        let w = p.warm_start;
        let dt = p.discretization_time;
        self.ref_poses.clear();
        self.ref_poses
            .extend(self.reference.iter().map(|r| Pose::new(r[0], r[1], r[2])));
        self.fit.fit(&self.ref_poses, dt, w.fit);
        let m = self.fit.velocity.len();
        let steer = |kappa: f64| (p.wheel_base * kappa).atan();
        self.inputs.clear();
        for k in 0..m - 1 {
            let rate = (steer(self.fit.curvature[k + 1]) - steer(self.fit.curvature[k])) / dt;
            self.inputs.push(V2::new(self.fit.acceleration[k], rate));
        }
        let last = self.inputs[m - 2];
        self.inputs.push(last);

        let v_ref = self.fit.velocity[0];
        let steer_ref = steer(self.fit.curvature[0]);
        let accel_fb = -w.k_velocity_error_feedback * (z0[3] - v_ref);
        // nuPlan passes the ego pose as the reference and the reference pose as the current
        // one here; the swap is kept, so the correction has nuPlan's sign.
        let (cur, rf) = (&self.reference[0], z0);
        let x_error = cur[0] - rf[0];
        let y_error = cur[1] - rf[1];
        let heading_error = wrap_angle(cur[2] - rf[2]);
        let lateral_error = -x_error * rf[2].sin() + y_error * rf[2].cos();
        let steer_fb = -w.k_lateral_error
            * (lateral_error + w.lookahead_distance_lateral_error * heading_error);
        let steer_desired = steer_fb + steer_ref;
        let rate_fb = -w.k_steering_angle_error_feedback * (z0[4] - steer_desired);
        self.inputs[0][0] += accel_fb;
        self.inputs[0][1] += rate_fb;
        self.forward(z0)
    }
}

impl Default for IlqrTracker {
    fn default() -> Self {
        Self::new(IlqrParams::default()).expect("default iLQR parameters are valid")
    }
}

fn invert2(m: &M2) -> M2 {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    M2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det
}

impl Tracker for IlqrTracker {
    fn track(
        &mut self,
        current_us: i64,
        _next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        trajectory.check_covers(current_us)?;
        let p = self.params;
        let z0 = V5::new(
            state.x,
            state.y,
            state.heading,
            state.vx,
            state.steering_angle,
        );

        self.reference.clear();
        for k in 0..=p.n_horizon {
            let delta_s = k as f64 * p.discretization_time;
            let t = (delta_s * 1e6) as i64 + current_us;
            if t > trajectory.end_us() {
                break;
            }
            let s = trajectory.state_at(t)?;
            self.reference
                .push(V5::new(s.x, s.y, s.heading, s.vx, s.steering_angle));
        }
        if self.reference.len() < 3 {
            return Err(TrackError::TooShort {
                tracker: "ilqr",
                needed: 3,
                got: self.reference.len(),
            });
        }

        self.warm_start(&z0)?;
        for _ in 0..p.max_iterations {
            self.backward();
            let change = self.update_inputs();
            std::mem::swap(&mut self.inputs, &mut self.next_inputs);
            self.forward(&z0)?;
            if change < p.convergence_threshold {
                break;
            }
        }
        let u = self.inputs[0];
        super::check_command("ilqr", Command::new(u[0], u[1]))
    }
}
