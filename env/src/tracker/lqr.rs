//! nuPlan's LQR tracker (`LQRTracker`): decoupled longitudinal and lateral one-step LQRs over
//! a lumped horizon, on reference profiles fitted to the whole planned trajectory.

use super::fit::{FitPenalties, ProfileFit};
use super::{require_positive, resample_poses, TrackError, Tracker};
use crate::dynamics::Command;
use crate::geometry::{wrap_angle, Pose};
use crate::state::{us_to_s, EgoState};
use crate::trajectory::Trajectory;
use crate::vehicle::VehicleParameters;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Parameters of the LQR tracker; the defaults are nuPlan's `lqr_tracker.yaml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LqrParams {
    /// Weight on the velocity error.
    pub q_longitudinal: f64,
    /// Weight on the acceleration input.
    pub r_longitudinal: f64,
    /// Weights on [lateral error, heading error, steering angle].
    pub q_lateral: [f64; 3],
    /// Weight on the steering-rate input.
    pub r_lateral: f64,
    /// Discretisation of the profiles and the horizon [s].
    pub discretization_time: f64,
    /// Horizon in steps of `discretization_time`.
    pub tracking_horizon: usize,
    /// Penalties of the profile fits.
    pub fit: FitPenalties,
    /// Gain of the stopping P-controller.
    pub stopping_proportional_gain: f64,
    /// Below this speed (reference and ego) the stopping controller takes over [m/s].
    pub stopping_velocity: f64,
    /// Wheel base [m].
    pub wheel_base: f64,
}

impl Default for LqrParams {
    fn default() -> Self {
        Self {
            q_longitudinal: 10.0,
            r_longitudinal: 1.0,
            q_lateral: [1.0, 10.0, 0.0],
            r_lateral: 1.0,
            discretization_time: 0.1,
            tracking_horizon: 10,
            fit: FitPenalties::default(),
            stopping_proportional_gain: 0.5,
            stopping_velocity: 0.2,
            wheel_base: VehicleParameters::pacifica().wheel_base,
        }
    }
}

/// nuPlan's LQR tracker. Holds reusable buffers: no allocation per call once warm.
#[derive(Debug, Clone)]
pub struct LqrTracker {
    params: LqrParams,
    times_s: Vec<f64>,
    poses: Vec<Pose>,
    fit: ProfileFit,
    curvature_ref: Vec<f64>,
    /// Revision of the trajectory the fit belongs to (the fit depends on nothing else).
    fitted: Option<u64>,
}

impl LqrTracker {
    /// A tracker with the given parameters.
    pub fn new(params: LqrParams) -> Result<Self, TrackError> {
        require_positive("discretization_time", params.discretization_time)?;
        require_positive("tracking_horizon", params.tracking_horizon as f64)?;
        require_positive("wheel_base", params.wheel_base)?;
        require_positive("jerk_penalty", params.fit.jerk)?;
        require_positive("curvature_rate_penalty", params.fit.curvature_rate)?;
        Ok(Self {
            params,
            times_s: Vec::new(),
            poses: Vec::new(),
            fit: ProfileFit::default(),
            curvature_ref: Vec::new(),
            fitted: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &LqrParams {
        &self.params
    }

    fn longitudinal(&self, v0: f64, v_ref: f64) -> f64 {
        // One lumped step v_N = v0 + (N dt) a.
        let p = &self.params;
        let b = p.tracking_horizon as f64 * p.discretization_time;
        let e = v0 - v_ref;
        -(b * p.q_longitudinal * e) / (b * p.q_longitudinal * b + p.r_longitudinal)
    }

    fn lateral(&self, x0: Vector3<f64>, v0: f64, accel: f64) -> f64 {
        let p = &self.params;
        let dt = p.discretization_time;
        let mut a = Matrix3::<f64>::identity();
        let mut b = Vector3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        let input = Vector3::new(0.0, 0.0, dt);
        for (k, &kappa) in self.curvature_ref.iter().enumerate() {
            let v = v0 + k as f64 * dt * accel;
            let mut step = Matrix3::<f64>::identity();
            step[(0, 1)] = v * dt;
            step[(1, 2)] = v * dt / p.wheel_base;
            let affine = Vector3::new(0.0, -v * kappa * dt, 0.0);
            a = step * a;
            b = step * b + input;
            g = step * g + affine;
        }
        let mut e = a * x0 + g;
        e[1] = wrap_angle(e[1]);
        e[2] = wrap_angle(e[2]);
        let q = Matrix3::from_diagonal(&Vector3::from(p.q_lateral));
        let qb = q * b;
        -(qb.dot(&e)) / (b.dot(&qb) + p.r_lateral)
    }
}

impl Default for LqrTracker {
    fn default() -> Self {
        Self::new(LqrParams::default()).expect("default LQR parameters are valid")
    }
}

/// numpy's `np.interp` for increasing `xp`: clamped at both ends.
pub(super) fn np_interp(x: f64, xp: &[f64], fp: &[f64]) -> f64 {
    let n = xp.len();
    if x <= xp[0] {
        return fp[0];
    }
    if x >= xp[n - 1] {
        return fp[n - 1];
    }
    let j = xp.partition_point(|&t| t <= x) - 1;
    let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    slope * (x - xp[j]) + fp[j]
}

impl Tracker for LqrTracker {
    fn track(
        &mut self,
        current_us: i64,
        _next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        let p = self.params;
        // 1. Initial errors against the reference pose at the current time.
        let reference = trajectory.pose_at(current_us)?;
        let lateral_error = reference.lateral_offset_of(state.x, state.y);
        let heading_error = wrap_angle(state.heading - reference.heading);
        let v0 = state.vx;
        let x0 = Vector3::new(lateral_error, heading_error, state.steering_angle);

        // 2. Profiles fitted to the whole trajectory (reused while the trajectory is the same).
        if self.fitted != Some(trajectory.revision()) {
            self.fitted = None;
            resample_poses(
                trajectory,
                p.discretization_time,
                &mut self.times_s,
                &mut self.poses,
            )?;
            if self.poses.len() < 2 {
                return Err(TrackError::TooShort {
                    tracker: "lqr",
                    needed: 2,
                    got: self.poses.len(),
                });
            }
            self.fit.fit(&self.poses, p.discretization_time, p.fit);
            self.fitted = Some(trajectory.revision());
        }
        let m = self.fit.velocity.len();
        let t_now = us_to_s(current_us);
        let xp = &self.times_s[..m];
        let v_ref = np_interp(
            t_now + p.tracking_horizon as f64 * p.discretization_time,
            xp,
            &self.fit.velocity,
        );
        self.curvature_ref.clear();
        for k in 0..p.tracking_horizon {
            let t = t_now + k as f64 * p.discretization_time;
            self.curvature_ref
                .push(np_interp(t, xp, &self.fit.curvature));
        }

        // 3.-5. Stopping branch, else longitudinal and lateral LQR.
        let command = if v_ref <= p.stopping_velocity && v0 <= p.stopping_velocity {
            Command::new(-p.stopping_proportional_gain * (v0 - v_ref), 0.0)
        } else {
            let accel = self.longitudinal(v0, v_ref);
            Command::new(accel, self.lateral(x0, v0, accel))
        };
        super::check_command("lqr", command)
    }
}
