//! Generalized advantage estimation (Schulman et al. 2016) over a rollout, as a pure
//! function of slices.

/// How an env's episode continues after a step.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub enum StepEnd {
    /// The episode goes on: the next step's value bootstraps this one.
    #[default]
    Continue,
    /// The episode reached a terminal state: nothing follows.
    Terminated,
    /// The episode was cut off (time limit, end of the rollout's data): the value of the
    /// final observation, `bootstrap`, stands for what would have followed.
    Truncated {
        /// V(final observation).
        bootstrap: f32,
    },
}

/// Computes advantages and returns (`advantage + value`) of a rollout of `T` steps of
/// `N = next_values.len()` envs, every slice laid out `[T][N]` (step-major).
///
/// `values[t][i]` is V(s_t) of env i; `ends[t][i]` says how its episode continues after
/// step t; `next_values[i]` is V of the observation after the rollout's last step, which
/// bootstraps steps that [`StepEnd::Continue`] past the end. With `d_t` the TD error,
/// `d_t = r_t + gamma * V_next - V(s_t)` where `V_next` is 0 after a termination, the
/// bootstrap value after a truncation, the next value otherwise; and
/// `A_t = d_t + gamma * lambda * A_{t+1}` within an episode, `A_t = d_t` at its last step.
///
/// # Panics
/// If the slices' lengths disagree.
#[allow(clippy::too_many_arguments)] // the slices of a rollout, as the formula names them
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    ends: &[StepEnd],
    next_values: &[f32],
    gamma: f64,
    lambda: f64,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = next_values.len();
    let len = rewards.len();
    assert!(
        n > 0
            && len.is_multiple_of(n)
            && values.len() == len
            && ends.len() == len
            && advantages.len() == len
            && returns.len() == len,
        "gae: inconsistent slice lengths"
    );
    let steps = len / n;
    for (i, &last_value) in next_values.iter().enumerate() {
        let mut next_advantage = 0.0_f64;
        let mut next_value = f64::from(last_value);
        for t in (0..steps).rev() {
            let k = t * n + i;
            let value = f64::from(values[k]);
            let (bootstrap, continues) = match ends[k] {
                StepEnd::Continue => (next_value, true),
                StepEnd::Terminated => (0.0, false),
                StepEnd::Truncated { bootstrap } => (f64::from(bootstrap), false),
            };
            let delta = f64::from(rewards[k]) + gamma * bootstrap - value;
            let advantage = delta
                + if continues {
                    gamma * lambda * next_advantage
                } else {
                    0.0
                };
            advantages[k] = advantage as f32;
            returns[k] = (advantage + value) as f32;
            next_advantage = advantage;
            next_value = value;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One env, four steps: a termination after step 1, a truncation after step 2 (final
    /// value 5), and the rollout ends after step 3 (next value 10). gamma 0.5, lambda 0.5.
    ///
    /// By hand, d_t = r_t + gamma * V_next - V_t:
    /// - t=3: r=1, V=2, continues into next value 10: d = 1 + 5 - 2 = 4;  A = 4.
    /// - t=2: r=2, V=4, truncated, bootstrap 5:         d = 2 + 2.5 - 4 = 0.5; A = 0.5
    ///   (no carry from t=3, another episode).
    /// - t=1: r=0, V=1, terminated:                    d = 0 + 0 - 1 = -1; A = -1.
    /// - t=0: r=1, V=3, continues into V_1 = 1:        d = 1 + 0.5 - 3 = -1.5;
    ///   A = -1.5 + 0.25 * (-1) = -1.75.
    ///
    /// Returns are A + V: 1.25, 0, 4.5, 6.
    #[test]
    fn hand_computed_example() {
        let rewards = [1.0, 0.0, 2.0, 1.0];
        let values = [3.0, 1.0, 4.0, 2.0];
        let ends = [
            StepEnd::Continue,
            StepEnd::Terminated,
            StepEnd::Truncated { bootstrap: 5.0 },
            StepEnd::Continue,
        ];
        let mut advantages = [0.0; 4];
        let mut returns = [0.0; 4];
        gae(
            &rewards,
            &values,
            &ends,
            &[10.0],
            0.5,
            0.5,
            &mut advantages,
            &mut returns,
        );
        assert_eq!(advantages, [-1.75, -1.0, 0.5, 4.0]);
        assert_eq!(returns, [1.25, 0.0, 4.5, 6.0]);
    }

    /// Two envs interleaved step-major are computed independently: env 1 is env 0 of
    /// [`hand_computed_example`], env 0 a constant reward 1 with zero values that never
    /// ends (gamma 0.5, lambda 1: A_3 = 1 + 0.5 * 2 = 2, A_2 = 1 + 0.5 * 2 = 2, ...).
    #[test]
    fn envs_are_independent() {
        let rewards = [1.0, 1.0, 1.0, 0.0, 1.0, 2.0, 1.0, 1.0];
        let values = [0.0, 3.0, 0.0, 1.0, 0.0, 4.0, 0.0, 2.0];
        let c = StepEnd::Continue;
        let ends = [
            c,
            c,
            c,
            StepEnd::Terminated,
            c,
            StepEnd::Truncated { bootstrap: 5.0 },
            c,
            c,
        ];
        let mut advantages = [0.0; 8];
        let mut returns = [0.0; 8];
        gae(
            &rewards,
            &values,
            &ends,
            &[2.0, 10.0],
            0.5,
            1.0,
            &mut advantages,
            &mut returns,
        );
        assert_eq!(
            [advantages[0], advantages[2], advantages[4], advantages[6]],
            [2.0; 4]
        );
        // Env 1 with lambda 1: t=0 gets -1.5 + 0.5 * (-1).
        assert_eq!(
            [advantages[1], advantages[3], advantages[5], advantages[7]],
            [-2.0, -1.0, 0.5, 4.0]
        );
        assert_eq!(returns[1], 1.0);
    }
}
