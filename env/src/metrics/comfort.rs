//! `ego_is_comfortable`: six bounds on filtered accelerations, jerks and yaw derivatives, with
//! the signals nuPlan's `state_extractors` produce:
//! - accelerations (box-centre longitudinal and lateral, rear-axle magnitude): Savitzky-Golay
//!   smoothing, polyorder 2, window min(8, n), rounded to 8 decimals;
//! - jerks: first derivative of the smoothed acceleration, polyorder 2, window min(15, n);
//! - yaw rate / acceleration: first (polyorder 2) / second (polyorder 3) derivative of the
//!   unwrapped heading, window min(5, n);
//!
//! derivatives taken with the mean time step and rounded to 8 decimals.

use super::savgol::{phase_unwrap, round8, savgol};
use super::{Context, MetricResult};

/// Lower bound of the box-centre longitudinal acceleration [m/s^2].
pub const MIN_LON_ACCEL: f64 = -4.05;
/// Upper bound of the box-centre longitudinal acceleration [m/s^2].
pub const MAX_LON_ACCEL: f64 = 2.40;
/// Bound of the absolute lateral acceleration [m/s^2].
pub const MAX_ABS_LAT_ACCEL: f64 = 4.89;
/// Bound of the absolute yaw rate [rad/s].
pub const MAX_ABS_YAW_RATE: f64 = 0.95;
/// Bound of the absolute yaw acceleration [rad/s^2].
pub const MAX_ABS_YAW_ACCEL: f64 = 1.93;
/// Bound of the absolute longitudinal jerk [m/s^3].
pub const MAX_ABS_LON_JERK: f64 = 4.13;
/// Bound of the absolute jerk of the acceleration magnitude [m/s^3].
pub const MAX_ABS_MAG_JERK: f64 = 8.37;

fn smoothed_accel(a: &[f64]) -> Vec<f64> {
    savgol(a, 8, 2, 0, 1.0).into_iter().map(round8).collect()
}

fn derivative(x: &[f64], window: usize, polyorder: usize, deriv: usize, dt: f64) -> Vec<f64> {
    savgol(x, window, polyorder, deriv, dt)
        .into_iter()
        .map(round8)
        .collect()
}

/// Checks the bounds at every iteration (strict inequalities).
pub(super) fn ego_is_comfortable(ctx: &Context) -> MetricResult {
    let ego = ctx.ego();
    let d = ctx.rear_to_center;
    let dt = ctx.dt_s;
    let lon: Vec<f64> = ego.iter().map(|s| s.center_acceleration(d).0).collect();
    let lat: Vec<f64> = ego.iter().map(|s| s.center_acceleration(d).1).collect();
    let mag: Vec<f64> = ego.iter().map(|s| s.ax.hypot(s.ay)).collect();
    let lon = smoothed_accel(&lon);
    let lat = smoothed_accel(&lat);
    let lon_jerk = derivative(&lon, 15, 2, 1, dt);
    let mag_jerk = derivative(&smoothed_accel(&mag), 15, 2, 1, dt);
    let heading = phase_unwrap(&ego.iter().map(|s| s.heading).collect::<Vec<_>>());
    let yaw_rate = derivative(&heading, 5, 2, 1, dt);
    let yaw_accel = derivative(&heading, 5, 3, 2, dt);
    let series: Vec<f64> = (0..ego.len())
        .map(|k| {
            let ok = lon[k] > MIN_LON_ACCEL
                && lon[k] < MAX_LON_ACCEL
                && lat[k].abs() < MAX_ABS_LAT_ACCEL
                && yaw_rate[k].abs() < MAX_ABS_YAW_RATE
                && yaw_accel[k].abs() < MAX_ABS_YAW_ACCEL
                && lon_jerk[k].abs() < MAX_ABS_LON_JERK
                && mag_jerk[k].abs() < MAX_ABS_MAG_JERK;
            f64::from(u8::from(ok))
        })
        .collect();
    let score = if series.iter().all(|&v| v == 1.0) {
        1.0
    } else {
        0.0
    };
    MetricResult {
        name: "ego_is_comfortable",
        score,
        series,
    }
}
