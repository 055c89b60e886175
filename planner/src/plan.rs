//! From a network's planned poses to the simulator's trajectory (spec section 4,
//! "Simulation wiring"): the poses, given at 0.1 s steps in the ego's rear-axle frame, go to
//! the global frame; velocities, accelerations and yaw rates come from finite differences;
//! the current ego state is prepended (80 poses -> 81 states).

use gapsim_env::geometry::wrap_angle;
use gapsim_env::planner::PlanError;
use gapsim_env::state::EgoState;
use gapsim_env::trajectory::Trajectory;

/// Time between planned poses [us].
pub const POSE_STEP_US: i64 = 100_000;

/// Writes `current` followed by `poses` (x, y, heading in `current`'s rear-axle frame, one
/// per 0.1 s) into `out` as global ego states. `states` is reused scratch space.
///
/// State `i` (from 1) has the backward-difference velocity of poses `i-1 -> i` in its own
/// body frame, the difference of consecutive velocities as acceleration (state 0's velocity
/// is the current one) and the wrapped heading difference as yaw rate.
pub fn poses_to_trajectory(
    planner: &str,
    current: &EgoState,
    poses: &[[f32; 3]],
    states: &mut Vec<EgoState>,
    out: &mut Trajectory,
) -> Result<(), PlanError> {
    let (c, s) = (current.heading.cos(), current.heading.sin());
    let dt = POSE_STEP_US as f64 * 1e-6;
    states.clear();
    states.push(*current);
    for (i, p) in poses.iter().enumerate() {
        let (x, y, h) = (p[0] as f64, p[1] as f64, p[2] as f64);
        if !(x.is_finite() && y.is_finite() && h.is_finite()) {
            return Err(PlanError::Failed {
                planner: planner.to_owned(),
                reason: format!("pose {i} of the network's plan is not finite: ({x}, {y}, {h})"),
            });
        }
        let prev = states[states.len() - 1];
        let gx = current.x + c * x - s * y;
        let gy = current.y + s * x + c * y;
        let heading = wrap_angle(current.heading + h);
        let (dx, dy) = ((gx - prev.x) / dt, (gy - prev.y) / dt);
        let (hc, hs) = (heading.cos(), heading.sin());
        let vx = hc * dx + hs * dy;
        let vy = -hs * dx + hc * dy;
        states.push(EgoState {
            time_us: current.time_us + (i as i64 + 1) * POSE_STEP_US,
            x: gx,
            y: gy,
            heading,
            vx,
            vy,
            ax: (vx - prev.vx) / dt,
            ay: (vy - prev.vy) / dt,
            yaw_rate: wrap_angle(heading - prev.heading) / dt,
            ..Default::default()
        });
    }
    out.assign(states).map_err(|source| PlanError::Trajectory {
        planner: planner.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_poses_become_a_constant_speed_trajectory() {
        let current = EgoState {
            time_us: 5_000_000,
            x: 10.0,
            y: -3.0,
            heading: std::f64::consts::FRAC_PI_2,
            vx: 5.0,
            ..Default::default()
        };
        // 5 m/s along the ego's x axis, which points along global +y
        let poses: Vec<[f32; 3]> = (1..=80).map(|i| [0.5 * i as f32, 0.0, 0.0]).collect();
        let (mut states, mut out) = (Vec::new(), Trajectory::default());
        poses_to_trajectory("t", &current, &poses, &mut states, &mut out).unwrap();
        let st = out.states();
        assert_eq!(st.len(), 81);
        assert_eq!(st[0], current);
        let last = st[80];
        assert_eq!(last.time_us, 13_000_000);
        assert!((last.x - 10.0).abs() < 1e-5 && (last.y - 37.0).abs() < 1e-5);
        for s in &st[1..] {
            assert!((s.vx - 5.0).abs() < 1e-4 && s.vy.abs() < 1e-4, "{s:?}");
            assert!(s.ax.abs() < 1e-3 && s.yaw_rate.abs() < 1e-9);
        }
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
            &EgoState::default(),
            &poses,
            &mut Vec::new(),
            &mut Trajectory::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("pose 7"), "{err}");
    }
}
