//! The paper's per-step reward (spec `rl-adapter.md`, table "reward terms"): position
//! tracking, action and action-rate penalties, and the nuPlan comfort bounds.

use super::RewardWeights;
use crate::state::EgoState;

/// Number of reward terms.
pub const REWARD_TERMS: usize = 6;

/// The terms' names, in the order of [`RewardTerms`] and of `EpisodeStats::terms`.
pub const REWARD_TERM_NAMES: [&str; REWARD_TERMS] = [
    "tracking",
    "action",
    "action_rate",
    "accel_limit",
    "jerk_limit",
    "yaw_rate",
];

/// One step's weighted reward terms; the reward is their sum.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms(pub [f64; REWARD_TERMS]);

impl RewardTerms {
    /// The terms for a step that moved the ego to `state` (from a state with longitudinal
    /// acceleration `prev_accel`, `dt` seconds earlier) with normalised action `u` after
    /// `u_prev`, landing `deviation` metres from the planned position for that time.
    pub fn compute(
        w: &RewardWeights,
        deviation: f64,
        u: [f64; 2],
        u_prev: [f64; 2],
        state: &EgoState,
        prev_accel: f64,
        dt: f64,
    ) -> Self {
        let indicator = |b: bool| f64::from(u8::from(b));
        let du = [u[0] - u_prev[0], u[1] - u_prev[1]];
        let jerk = (state.ax - prev_accel) / dt;
        Self([
            w.tracking * (-w.tracking_scale * deviation).exp(),
            w.action * (u[0] * u[0] + u[1] * u[1]),
            w.action_rate * (du[0] * du[0] + du[1] * du[1]),
            w.accel_limit * indicator(state.ax > w.accel_threshold),
            w.jerk_limit * indicator(jerk.abs() > w.jerk_threshold),
            w.yaw_rate * indicator(state.yaw_rate.abs() > w.yaw_rate_threshold),
        ])
    }

    /// The reward: the sum of the terms.
    pub fn total(&self) -> f64 {
        self.0.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_step_earns_one() {
        let w = RewardWeights::default();
        let s = EgoState {
            vx: 10.0,
            ..Default::default()
        };
        let r = RewardTerms::compute(&w, 0.0, [0.0, 0.0], [0.0, 0.0], &s, 0.0, 0.1);
        assert_eq!(r.0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.total(), 1.0);
    }

    #[test]
    fn each_term_by_hand() {
        let w = RewardWeights::default();
        // a_x 3 > 2.4; jerk (3 - 2) / 0.1 = 10 > 4; yaw rate 1.0 > 0.95
        let s = EgoState {
            ax: 3.0,
            yaw_rate: -1.0,
            ..Default::default()
        };
        let r = RewardTerms::compute(&w, 0.1, [0.5, -1.0], [0.0, 1.0], &s, 2.0, 0.1);
        let expected = [
            (-1.5f64).exp(),
            -0.01 * (0.25 + 1.0),
            -0.1 * (0.25 + 4.0),
            -1.0,
            -1.0,
            -0.5,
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
        let r = RewardTerms::compute(&w, 0.0, [0.0; 2], [0.0; 2], &s, 2.4, 0.1);
        assert_eq!(&r.0[3..], &[0.0, 0.0, 0.0]);
    }
}
