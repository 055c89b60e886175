//! A toy [`VectorEnv`] for tests and benchmarks: one-dimensional target reaching.
//!
//! Each env has a position and a target, both uniform in [-1, 1] at the start of an
//! episode. The observation is `position - target`; the action (clipped to [-1, 1]) moves
//! the position by `0.1 * action`; the reward is `-|position - target|` after the move.
//! Episodes are truncated after [`TargetReaching::EPISODE_LENGTH`] steps (never
//! terminated). The return of the policy that never moves is `-50 E|d0| = -33.3` in
//! expectation, that of the optimal policy (full speed to the target, then stay) about
//! -3.0 (see [`TargetReaching::optimal_action`]).

use gapsim_env::rl::{
    AutoresetMode, DoneReason, EpisodeStats, RlError, StepView, VectorEnv, REWARD_TERMS,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `num_envs` target-reaching episodes.
pub struct TargetReaching {
    mode: AutoresetMode,
    rng: ChaCha8Rng,
    position: Vec<f32>,
    target: Vec<f32>,
    steps: Vec<usize>,
    episode_return: Vec<f64>,
    /// NextStep mode: the env ended at the previous step and resets at this one.
    pending_reset: Vec<bool>,
    obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_obs: Vec<f32>,
    finished: Vec<EpisodeStats>,
    started: bool,
}

impl TargetReaching {
    /// Steps per episode.
    pub const EPISODE_LENGTH: usize = 50;
    /// Position change per step at action 1.
    pub const SPEED: f32 = 0.1;

    /// `num_envs` envs with the given autoreset mode (the trainer needs SameStep).
    pub fn new(num_envs: usize, mode: AutoresetMode) -> Self {
        Self {
            mode,
            rng: ChaCha8Rng::seed_from_u64(0),
            position: vec![0.0; num_envs],
            target: vec![0.0; num_envs],
            steps: vec![0; num_envs],
            episode_return: vec![0.0; num_envs],
            pending_reset: vec![false; num_envs],
            obs: vec![0.0; num_envs],
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            final_obs: vec![0.0; num_envs],
            finished: Vec::with_capacity(num_envs),
            started: false,
        }
    }

    /// The optimal action at observation `obs`: towards the target, at full speed until
    /// within one step of it, then exactly onto it.
    pub fn optimal_action(obs: f32) -> f32 {
        (-obs / Self::SPEED).clamp(-1.0, 1.0)
    }

    fn start_episode(&mut self, i: usize) {
        self.position[i] = self.rng.random_range(-1.0..1.0);
        self.target[i] = self.rng.random_range(-1.0..1.0);
        self.steps[i] = 0;
        self.episode_return[i] = 0.0;
        self.obs[i] = self.position[i] - self.target[i];
    }

    fn view(&self) -> StepView<'_> {
        StepView {
            obs: &self.obs,
            reward: &self.reward,
            terminated: &self.terminated,
            truncated: &self.truncated,
            final_obs: &self.final_obs,
            finished: &self.finished,
        }
    }
}

impl VectorEnv for TargetReaching {
    fn num_envs(&self) -> usize {
        self.position.len()
    }

    fn observation_size(&self) -> usize {
        1
    }

    fn action_size(&self) -> usize {
        1
    }

    fn autoreset_mode(&self) -> AutoresetMode {
        self.mode
    }

    fn reset(&mut self, seed: u64) -> Result<StepView<'_>, RlError> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        for i in 0..self.num_envs() {
            self.start_episode(i);
        }
        self.reward.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.pending_reset.fill(false);
        self.final_obs.copy_from_slice(&self.obs);
        self.finished.clear();
        self.started = true;
        Ok(self.view())
    }

    fn step(&mut self, actions: &[f32]) -> Result<StepView<'_>, RlError> {
        let n = self.num_envs();
        if !self.started {
            return Err(RlError::NotReset);
        }
        if actions.len() != n {
            return Err(RlError::ActionShape {
                expected: n,
                num_envs: n,
                action_size: 1,
                got: actions.len(),
            });
        }
        if let Some(env) = actions.iter().position(|a| !a.is_finite()) {
            return Err(RlError::NonFiniteAction {
                env,
                component: 0,
                name: "move",
                value: actions[env],
            });
        }
        self.finished.clear();
        for (i, &action) in actions.iter().enumerate() {
            if self.pending_reset[i] {
                self.pending_reset[i] = false;
                self.start_episode(i);
                self.reward[i] = 0.0;
                self.truncated[i] = false;
                continue;
            }
            self.position[i] += Self::SPEED * action.clamp(-1.0, 1.0);
            let distance = self.position[i] - self.target[i];
            self.reward[i] = -distance.abs();
            self.obs[i] = distance;
            self.steps[i] += 1;
            self.episode_return[i] += f64::from(self.reward[i]);
            self.truncated[i] = self.steps[i] == Self::EPISODE_LENGTH;
            if self.truncated[i] {
                self.final_obs[i] = distance;
                let mut terms = [0.0; REWARD_TERMS];
                terms[0] = self.episode_return[i];
                self.finished.push(EpisodeStats {
                    env: i,
                    scenario: 0,
                    episode_return: self.episode_return[i],
                    length: self.steps[i],
                    terms,
                    reason: DoneReason::EndOfScenario,
                    error: None,
                    cls: None,
                });
                match self.mode {
                    AutoresetMode::SameStep => self.start_episode(i),
                    AutoresetMode::NextStep => self.pending_reset[i] = true,
                }
            }
        }
        Ok(self.view())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Estimates (over 20,000 episodes) the returns quoted in the module doc.
    #[test]
    fn baseline_returns() {
        let mut env = TargetReaching::new(1000, AutoresetMode::SameStep);
        let run = |env: &mut TargetReaching, policy: fn(f32) -> f32| {
            let mut obs = env.reset(3).unwrap().obs.to_vec();
            let (mut sum, mut count) = (0.0, 0);
            for _ in 0..TargetReaching::EPISODE_LENGTH * 20 {
                let actions: Vec<f32> = obs.iter().map(|&o| policy(o)).collect();
                let view = env.step(&actions).unwrap();
                for e in view.finished {
                    sum += e.episode_return;
                    count += 1;
                }
                obs.copy_from_slice(view.obs);
            }
            assert_eq!(count, 20_000);
            sum / count as f64
        };
        let still = run(&mut env, |_| 0.0);
        let optimal = run(&mut env, TargetReaching::optimal_action);
        assert!((still + 33.3).abs() < 0.5, "{still}");
        assert!((optimal + 3.0).abs() < 0.1, "{optimal}");
    }

    #[test]
    fn next_step_mode_resets_one_step_late() {
        let mut env = TargetReaching::new(1, AutoresetMode::NextStep);
        env.reset(0).unwrap();
        for _ in 0..TargetReaching::EPISODE_LENGTH - 1 {
            assert!(!env.step(&[0.0]).unwrap().truncated[0]);
        }
        let last = env.step(&[0.0]).unwrap();
        assert!(last.truncated[0] && last.obs == last.final_obs);
        let first = env.step(&[1.0]).unwrap();
        assert!(!first.truncated[0] && first.reward[0] == 0.0 && first.finished.is_empty());
    }
}
