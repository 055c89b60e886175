//! From a network's planned poses to the simulator's trajectory, as planTF's planner makes
//! it (`ImitationPlanner._get_global_trajectory` and `global_trajectory_to_states`, which
//! call nuPlan's `_get_velocity_and_acceleration` in `ml_planner/transform_utils.py`):
//!
//! 1. the poses, given at 0.1 s steps in the ego's rear-axle frame, go to the global frame
//!    ([`local_to_global`]);
//! 2. velocities and accelerations come from a Savitzky-Golay fit (window 5, order 2, scipy's
//!    `interp` ends, `approximate_derivatives` of nuPlan's state extractors) over the ego
//!    history's positions followed by the planned positions, so that the plan's first
//!    velocities continue the driven ones; they are projected on each planned pose's heading
//!    in nuPlan's "ds" frame: longitudinal `vx cos h + vy sin h`, lateral
//!    `vx sin h - vy cos h` (nuPlan's sign, kept; it is the negative of the body-frame
//!    lateral component);
//! 3. yaw rate and steering angle of the planned states are 0, as nuPlan's
//!    `EgoState.build_from_rear_axle` leaves them; the current ego state is prepended
//!    (80 poses -> 81 states) ([`plan_states`]).
//!
//! nuPlan resamples the planned poses to the history's time step before differentiating;
//! gapsim's histories are at the plans' 0.1 s, where that resampling is the identity, and a
//! history at another step is refused with an error.

use gapsim_env::geometry::wrap_angle;
use gapsim_env::metrics::savgol;
use gapsim_env::planner::PlanError;
use gapsim_env::state::EgoState;
use gapsim_env::trajectory::Trajectory;

/// Time between planned poses [us].
pub const POSE_STEP_US: i64 = 100_000;
/// Samples of the Savitzky-Golay window of nuPlan's `approximate_derivatives`.
pub const SAVGOL_WINDOW: usize = 5;
/// Polynomial order of that fit.
pub const SAVGOL_ORDER: usize = 2;

/// Writes `poses` (x, y, heading in `current`'s rear-axle frame, one per 0.1 s) into `out`
/// as global poses (x, y, wrapped heading). Errors on a non-finite pose, naming it.
pub fn local_to_global(
    planner: &str,
    current: &EgoState,
    poses: &[[f32; 3]],
    out: &mut Vec<[f64; 3]>,
) -> Result<(), PlanError> {
    let (c, s) = (current.heading.cos(), current.heading.sin());
    out.clear();
    for (i, p) in poses.iter().enumerate() {
        let (x, y, h) = (p[0] as f64, p[1] as f64, p[2] as f64);
        if !(x.is_finite() && y.is_finite() && h.is_finite()) {
            return Err(PlanError::Failed {
                planner: planner.to_owned(),
                reason: format!("pose {i} of the network's plan is not finite: ({x}, {y}, {h})"),
            });
        }
        out.push([
            current.x + c * x - s * y,
            current.y + s * x + c * y,
            wrap_angle(current.heading + h),
        ]);
    }
    Ok(())
}

/// Writes the current ego state (the last of `history`, which holds the ego history oldest
/// first) followed by the global `poses` (at 0.1 s, 0.2 s, ... after it) into `out` as ego
/// states, with nuPlan's Savitzky-Golay velocities and accelerations (see the module
/// documentation). `states` is reused scratch space.
///
/// Errors when the history is empty, when its last step is not 0.1 s, or when the states
/// do not form a trajectory.
pub fn plan_states(
    planner: &str,
    history: &[EgoState],
    poses: &[[f64; 3]],
    states: &mut Vec<EgoState>,
    out: &mut Trajectory,
) -> Result<(), PlanError> {
    let fail = |reason: String| PlanError::Failed {
        planner: planner.to_owned(),
        reason,
    };
    let current = *history
        .last()
        .ok_or_else(|| fail("empty ego history".to_owned()))?;
    if let [.., before, _] = history {
        let step = current.time_us - before.time_us;
        if step != POSE_STEP_US {
            return Err(fail(format!(
                "the ego history's last step is {} s; planned poses are 0.1 s apart and the \
                 velocity fit needs a 10 Hz history",
                step as f64 * 1e-6
            )));
        }
    }
    let (vx, vy, ax, ay) = derivatives(history, poses);
    states.clear();
    states.push(current);
    for (i, p) in poses.iter().enumerate() {
        let (c, s) = (p[2].cos(), p[2].sin());
        states.push(EgoState {
            time_us: current.time_us + (i as i64 + 1) * POSE_STEP_US,
            x: p[0],
            y: p[1],
            heading: p[2],
            vx: vx[i] * c + vy[i] * s,
            vy: vx[i] * s - vy[i] * c,
            ax: ax[i] * c + ay[i] * s,
            ay: ax[i] * s - ay[i] * c,
            ..Default::default()
        });
    }
    out.assign(states).map_err(|source| PlanError::Trajectory {
        planner: planner.to_owned(),
        source,
    })
}

/// Global-frame velocity and acceleration (x and y) at each planned pose: the Savitzky-Golay
/// first and second derivatives of the history's positions followed by the poses'.
fn derivatives(
    history: &[EgoState],
    poses: &[[f64; 3]],
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let h = history.len();
    let xs: Vec<f64> = history
        .iter()
        .map(|s| s.x)
        .chain(poses.iter().map(|p| p[0]))
        .collect();
    let ys: Vec<f64> = history
        .iter()
        .map(|s| s.y)
        .chain(poses.iter().map(|p| p[1]))
        .collect();
    // numpy's mean of the time differences: (last - first) / (n - 1)
    let n = xs.len();
    let span_us = history[h - 1].time_us - history[0].time_us + poses.len() as i64 * POSE_STEP_US;
    let delta = if n > 1 {
        span_us as f64 * 1e-6 / (n - 1) as f64
    } else {
        POSE_STEP_US as f64 * 1e-6
    };
    let d = |x: &[f64], deriv: usize| -> Vec<f64> {
        savgol(x, SAVGOL_WINDOW, SAVGOL_ORDER, deriv, delta).split_off(h)
    };
    (d(&xs, 1), d(&ys, 1), d(&xs, 2), d(&ys, 2))
}

/// [`local_to_global`] then [`plan_states`]: the trajectory of a network's relative poses
/// planned from the last state of `history`. `global` and `states` are reused scratch space.
pub fn poses_to_trajectory(
    planner: &str,
    history: &[EgoState],
    poses: &[[f32; 3]],
    global: &mut Vec<[f64; 3]>,
    states: &mut Vec<EgoState>,
    out: &mut Trajectory,
) -> Result<(), PlanError> {
    let current = history.last().ok_or_else(|| PlanError::Failed {
        planner: planner.to_owned(),
        reason: "empty ego history".to_owned(),
    })?;
    local_to_global(planner, current, poses, global)?;
    plan_states(planner, history, global, states, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(time_us: i64, x: f64, y: f64, heading: f64) -> EgoState {
        EgoState {
            time_us,
            x,
            y,
            heading,
            ..Default::default()
        }
    }

    /// A history of `n` states 0.1 s apart ending at `current`, `speed` m/s along its
    /// heading.
    fn straight_history(current: &EgoState, n: usize, speed: f64) -> Vec<EgoState> {
        let (c, s) = (current.heading.cos(), current.heading.sin());
        (0..n)
            .map(|k| {
                let back = (n - 1 - k) as f64 * 0.1 * speed;
                EgoState {
                    vx: speed,
                    ..state(
                        current.time_us - (n - 1 - k) as i64 * POSE_STEP_US,
                        current.x - back * c,
                        current.y - back * s,
                        current.heading,
                    )
                }
            })
            .collect()
    }

    fn convert(history: &[EgoState], poses: &[[f32; 3]]) -> Trajectory {
        let mut out = Trajectory::default();
        poses_to_trajectory(
            "t",
            history,
            poses,
            &mut Vec::new(),
            &mut Vec::new(),
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn straight_poses_become_a_constant_speed_trajectory() {
        let current = EgoState {
            vx: 5.0,
            ..state(5_000_000, 10.0, -3.0, std::f64::consts::FRAC_PI_2)
        };
        let history = straight_history(&current, 21, 5.0);
        // 5 m/s along the ego's x axis, which points along global +y
        let poses: Vec<[f32; 3]> = (1..=80).map(|i| [0.5 * i as f32, 0.0, 0.0]).collect();
        let out = convert(&history, &poses);
        let st = out.states();
        assert_eq!(st.len(), 81);
        assert_eq!(st[0], current);
        let last = st[80];
        assert_eq!(last.time_us, 13_000_000);
        assert!((last.x - 10.0).abs() < 1e-5 && (last.y - 37.0).abs() < 1e-5);
        for s in &st[1..] {
            assert!((s.vx - 5.0).abs() < 1e-4 && s.vy.abs() < 1e-4, "{s:?}");
            assert!(s.ax.abs() < 1e-3 && s.ay.abs() < 1e-3, "{s:?}");
            assert_eq!((s.yaw_rate, s.steering_angle), (0.0, 0.0));
        }
    }

    /// The worked example: 1-D positions (heading 0) of a history at rest and a plan that
    /// starts to accelerate. Window 5, order 2 (scipy `savgol_filter`, dt 0.1 s):
    /// interior first derivative `(-2, -1, 0, 1, 2) / 10 / dt`, second derivative
    /// `(2, -1, -2, -1, 2) / 7 / dt^2`; the last two samples come from the quadratic through
    /// the last five.
    #[test]
    fn velocities_and_accelerations_follow_nuplans_savitzky_golay_fit() {
        // history x = 0, 0, 0 (t = -0.2, -0.1, 0); plan x = 0.01, 0.04, 0.09, 0.16, 0.25,
        // 0.36 (x = t^2: 2 m/s^2 from t = 0)
        let history: Vec<EgoState> = (0..3)
            .map(|k| state(-200_000 + k * POSE_STEP_US, 0.0, 0.0, 0.0))
            .collect();
        let xs = [0.01f32, 0.04, 0.09, 0.16, 0.25, 0.36];
        let poses: Vec<[f32; 3]> = xs.iter().map(|&x| [x, 0.0, 0.0]).collect();
        let out = convert(&history, &poses);
        let st = out.states();
        let all: [f64; 9] = [0.0, 0.0, 0.0, 0.01, 0.04, 0.09, 0.16, 0.25, 0.36];
        let v_interior = |i: usize| {
            (-2.0 * all[i - 2] - all[i - 1] + all[i + 1] + 2.0 * all[i + 2]) / 10.0 / 0.1
        };
        let a_interior = |i: usize| {
            (2.0 * all[i - 2] - all[i - 1] - 2.0 * all[i] - all[i + 1] + 2.0 * all[i + 2])
                / 7.0
                / 0.01
        };
        // plan pose 1 is sample 3: v = (-0 - 0 + 0.04 + 0.18) / 1 = 0.22 m/s; a = (0 - 0 - 0.02
        // - 0.04 + 0.18) / 0.07 = 1.714 m/s^2: the fit sees the ego at rest before it
        assert!((v_interior(3) - 0.22).abs() < 1e-12);
        assert!((a_interior(3) - 0.12 / 0.07).abs() < 1e-9);
        for i in 3..7 {
            assert!(
                (st[i - 2].vx - v_interior(i)).abs() < 1e-6,
                "v at {i}: {:?}",
                st[i - 2]
            );
            assert!(
                (st[i - 2].ax - a_interior(i)).abs() < 1e-4,
                "a at {i}: {:?}",
                st[i - 2]
            );
        }
        // the last five samples lie exactly on x = t^2 (t = 0.1 .. 0.5 relative to sample 4):
        // the quadratic is exact, v = 2 t, a = 2
        assert!((st[5].vx - 2.0 * 0.5).abs() < 1e-5, "{:?}", st[5]);
        assert!((st[6].vx - 2.0 * 0.6).abs() < 1e-5, "{:?}", st[6]);
        assert!((st[6].ax - 2.0).abs() < 1e-3, "{:?}", st[6]);
        for s in &st[1..] {
            assert!(s.vy.abs() < 1e-12 && s.ay.abs() < 1e-12);
        }
    }

    #[test]
    fn lateral_components_use_nuplans_ds_sign() {
        // heading +90 deg, the plan moves along global -x at 1 m/s: body-frame lateral
        // velocity +1 (to the left), nuPlan's ds lateral vx sin h - vy cos h = -1
        let current = state(1_000_000, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let history: Vec<EgoState> = (0..5)
            .map(|k| {
                let t = (k as f64 - 4.0) * 0.1;
                state(600_000 + k * POSE_STEP_US, -t, 0.0, current.heading)
            })
            .collect();
        // in the ego frame (x along +y global) moving to global -x is moving along +y
        let poses: Vec<[f32; 3]> = (1..=10).map(|i| [0.0, 0.1 * i as f32, 0.0]).collect();
        let out = convert(&history, &poses);
        for s in &out.states()[1..] {
            assert!(s.vx.abs() < 1e-6, "{s:?}");
            assert!((s.vy + 1.0).abs() < 1e-5, "{s:?}");
        }
    }

    #[test]
    fn a_history_not_at_10_hz_is_refused() {
        let history = vec![state(0, 0.0, 0.0, 0.0), state(50_000, 0.1, 0.0, 0.0)];
        let poses = [[0.1f32, 0.0, 0.0], [0.2, 0.0, 0.0]];
        let err = poses_to_trajectory(
            "plantf",
            &history,
            &poses,
            &mut Vec::new(),
            &mut Vec::new(),
            &mut Trajectory::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("10 Hz"), "{err}");
    }

    #[test]
    fn a_nan_pose_is_an_error_naming_it() {
        let mut poses = vec![[0.0f32; 3]; 80];
        for (i, p) in poses.iter_mut().enumerate() {
            p[0] = i as f32;
        }
        poses[7][1] = f32::NAN;
        let err = poses_to_trajectory(
            "plantf",
            &[EgoState::default()],
            &poses,
            &mut Vec::new(),
            &mut Vec::new(),
            &mut Trajectory::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("pose 7"), "{err}");
    }
}
