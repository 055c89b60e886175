//! The per-step reward: the paper's terms (spec `rl-adapter.md`, table "reward terms":
//! position tracking, action and action-rate penalties, indicator comfort bounds) and the
//! terms an adapter behind a learned planner needs, all off by default: tracking over the
//! last plans' predictions, continuous penalties for nuPlan's six comfort bounds, and a
//! penalty at termination.

use super::RewardWeights;
use crate::metrics::comfort::{
    MAX_ABS_LAT_ACCEL, MAX_ABS_LON_JERK, MAX_ABS_MAG_JERK, MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_RATE,
    MAX_LON_ACCEL, MIN_LON_ACCEL,
};
use crate::state::EgoState;

/// Number of reward terms.
pub const REWARD_TERMS: usize = 8;

/// The terms' names, in the order of [`RewardTerms`] and of `EpisodeStats::terms`.
pub const REWARD_TERM_NAMES: [&str; REWARD_TERMS] = [
    "tracking",
    "action",
    "action_rate",
    "accel_limit",
    "jerk_limit",
    "yaw_rate",
    "comfort",
    "termination",
];

/// Largest `RewardWeights::tracking_horizon`: plans made up to 2 s earlier at 10 Hz.
pub const MAX_TRACKING_HORIZON: usize = 20;

/// What one step's reward is computed from.
#[derive(Debug, Clone, Copy)]
pub struct RewardInput<'a> {
    /// Distances [m] from the ego's rear axle after the step to the positions that the
    /// last plans predicted for that time, newest first: the current plan's first, then the
    /// plan made one step earlier, and so on (at least one; `tracking_horizon` of them when
    /// that many plans exist).
    pub deviations: &'a [f64],
    /// Normalised action of the step.
    pub u: [f64; 2],
    /// Normalised action of the step before.
    pub u_prev: [f64; 2],
    /// The ego after the step.
    pub state: &'a EgoState,
    /// The ego before the step.
    pub prev: &'a EgoState,
    /// Step length [s].
    pub dt: f64,
    /// Rear axle to box centre [m] (for the centre's accelerations, as nuPlan's metric).
    pub rear_axle_to_center: f64,
    /// The episode terminates at this step (deviation, collision or off road).
    pub terminated: bool,
}

/// One step's weighted reward terms; the reward is their sum.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms(pub [f64; REWARD_TERMS]);

impl RewardTerms {
    /// The weighted terms of one step.
    pub fn compute(w: &RewardWeights, input: &RewardInput) -> Self {
        let indicator = |b: bool| f64::from(u8::from(b));
        let RewardInput {
            u, u_prev, state, ..
        } = *input;
        let du = [u[0] - u_prev[0], u[1] - u_prev[1]];
        let jerk = (state.ax - input.prev.ax) / input.dt;
        let tracking = input
            .deviations
            .iter()
            .map(|d| (-w.tracking_scale * d).exp())
            .sum::<f64>()
            / input.deviations.len().max(1) as f64;
        Self([
            w.tracking * tracking,
            w.action * (u[0] * u[0] + u[1] * u[1]),
            w.action_rate * (du[0] * du[0] + du[1] * du[1]),
            w.accel_limit * indicator(state.ax > w.accel_threshold),
            w.jerk_limit * indicator(jerk.abs() > w.jerk_threshold),
            w.yaw_rate * indicator(state.yaw_rate.abs() > w.yaw_rate_threshold),
            w.comfort * comfort_excess(state, input.prev, input.dt, input.rear_axle_to_center),
            w.termination * indicator(input.terminated),
        ])
    }

    /// The reward: the sum of the terms.
    pub fn total(&self) -> f64 {
        self.0.iter().sum()
    }
}

/// How far one step exceeds nuPlan's six comfort bounds (spec section 7,
/// `ego_is_comfortable`): the sum over the bounds of the relative excess
/// `max(0, |x| / bound - 1)` (0 inside every bound, 1 for a signal at twice its bound).
/// The signals are the metric's, unfiltered: the box centre's longitudinal (bounds -4.05 and
/// 2.40 m/s^2) and lateral (4.89) acceleration, the yaw rate (0.95 rad/s) and the yaw
/// acceleration (1.93 rad/s^2, the yaw rate's change over the step), the longitudinal jerk
/// (4.13 m/s^3) and the jerk of the acceleration magnitude (8.37), both changes over the
/// step of `dt` seconds from `prev`.
pub fn comfort_excess(state: &EgoState, prev: &EgoState, dt: f64, rear_axle_to_center: f64) -> f64 {
    let excess = |v: f64, bound: f64| (v.abs() / bound - 1.0).max(0.0);
    let (lon, lat) = state.center_acceleration(rear_axle_to_center);
    let (prev_lon, _) = prev.center_acceleration(rear_axle_to_center);
    let lon_bound = if lon < 0.0 {
        -MIN_LON_ACCEL
    } else {
        MAX_LON_ACCEL
    };
    let magnitude = state.ax.hypot(state.ay);
    let prev_magnitude = prev.ax.hypot(prev.ay);
    excess(lon, lon_bound)
        + excess(lat, MAX_ABS_LAT_ACCEL)
        + excess(state.yaw_rate, MAX_ABS_YAW_RATE)
        + excess((state.yaw_rate - prev.yaw_rate) / dt, MAX_ABS_YAW_ACCEL)
        + excess((lon - prev_lon) / dt, MAX_ABS_LON_JERK)
        + excess((magnitude - prev_magnitude) / dt, MAX_ABS_MAG_JERK)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input<'a>(
        deviations: &'a [f64],
        u: [f64; 2],
        u_prev: [f64; 2],
        state: &'a EgoState,
        prev: &'a EgoState,
    ) -> RewardInput<'a> {
        RewardInput {
            deviations,
            u,
            u_prev,
            state,
            prev,
            dt: 0.1,
            rear_axle_to_center: 1.461,
            terminated: false,
        }
    }

    #[test]
    fn perfect_step_earns_one() {
        let w = RewardWeights::default();
        let s = EgoState {
            vx: 10.0,
            ..Default::default()
        };
        let r = RewardTerms::compute(&w, &input(&[0.0], [0.0; 2], [0.0; 2], &s, &s));
        assert_eq!(r.0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.total(), 1.0);
    }

    #[test]
    fn each_paper_term_by_hand() {
        let w = RewardWeights::default();
        // a_x 3 > 2.4; jerk (3 - 2) / 0.1 = 10 > 4; yaw rate 1.0 > 0.95
        let s = EgoState {
            ax: 3.0,
            yaw_rate: -1.0,
            ..Default::default()
        };
        let prev = EgoState {
            ax: 2.0,
            ..Default::default()
        };
        let r = RewardTerms::compute(&w, &input(&[0.1], [0.5, -1.0], [0.0, 1.0], &s, &prev));
        let expected = [
            (-1.5f64).exp(),
            -0.01 * (0.25 + 1.0),
            -0.1 * (0.25 + 4.0),
            -1.0,
            -1.0,
            -0.5,
            0.0,
            0.0,
        ];
        for (got, want) in r.0.iter().zip(expected) {
            assert!((got - want).abs() < 1e-15, "{got} vs {want}");
        }
        // just inside every bound: no comfort penalty
        let s = EgoState {
            ax: 2.4,
            yaw_rate: 0.95,
            ..Default::default()
        };
        let prev = EgoState {
            ax: 2.4,
            ..Default::default()
        };
        let r = RewardTerms::compute(&w, &input(&[0.0], [0.0; 2], [0.0; 2], &s, &prev));
        assert_eq!(&r.0[3..6], &[0.0, 0.0, 0.0]);
    }

    #[test]
    fn tracking_averages_over_the_plans_given() {
        let w = RewardWeights::default();
        let s = EgoState::default();
        // the current plan is met exactly, the plan one step older missed by 0.2 m
        let r = RewardTerms::compute(&w, &input(&[0.0, 0.2], [0.0; 2], [0.0; 2], &s, &s));
        let want = 0.5 * (1.0 + (-3.0f64).exp());
        assert!((r.0[0] - want).abs() < 1e-15, "{} vs {want}", r.0[0]);
    }

    #[test]
    fn comfort_excess_by_hand() {
        let d = 1.461;
        let calm = EgoState::default();
        assert_eq!(comfort_excess(&calm, &calm, 0.1, d), 0.0);
        // braking at -8.1 m/s^2 (twice -4.05), from -8.1: only the longitudinal bound
        let braking = EgoState {
            ax: -8.1,
            ..Default::default()
        };
        let e = comfort_excess(&braking, &braking, 0.1, d);
        assert!((e - 1.0).abs() < 1e-12, "{e}");
        // yaw rate 1.9 (twice 0.95) from 1.9: yaw rate's excess 1, and the centre's
        // longitudinal acceleration d * 1.9^2 = 5.274 m/s^2 against 2.40
        let turning = EgoState {
            yaw_rate: 1.9,
            ..Default::default()
        };
        let lon = d * 1.9 * 1.9;
        let want = 1.0 + (lon / 2.40 - 1.0);
        let e = comfort_excess(&turning, &turning, 0.1, d);
        assert!((e - want).abs() < 1e-12, "{e} vs {want}");
        // lateral 9.78 (twice 4.89), reached in one step from 9.78 - 0.1 * 8.37 * 3: the
        // lateral excess 1 and the magnitude jerk's 3 - 1 = 2
        let lateral = EgoState {
            ay: 9.78,
            ..Default::default()
        };
        let before = EgoState {
            ay: 9.78 - 0.1 * 8.37 * 3.0,
            ..Default::default()
        };
        let e = comfort_excess(&lateral, &before, 0.1, d);
        assert!((e - 3.0).abs() < 1e-9, "{e}");
        // the longitudinal jerk alone: 0 -> 0.826 m/s^2 in 0.1 s is 8.26 m/s^3, twice 4.13
        // (the magnitude jerk 8.26 stays under 8.37)
        let jerk = EgoState {
            ax: 0.826,
            ..Default::default()
        };
        let e = comfort_excess(&jerk, &calm, 0.1, d);
        assert!((e - 1.0).abs() < 1e-9, "{e}");
    }

    #[test]
    fn comfort_and_termination_weights_apply() {
        let w = RewardWeights {
            comfort: -0.5,
            termination: -10.0,
            ..RewardWeights::default()
        };
        let braking = EgoState {
            ax: -8.1,
            ..Default::default()
        };
        let mut i = input(&[0.0], [0.0; 2], [0.0; 2], &braking, &braking);
        let r = RewardTerms::compute(&w, &i);
        assert!((r.0[6] + 0.5).abs() < 1e-12);
        assert_eq!(r.0[7], 0.0);
        i.terminated = true;
        assert_eq!(RewardTerms::compute(&w, &i).0[7], -10.0);
    }
}
