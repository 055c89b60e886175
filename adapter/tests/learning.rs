//! PPO learns the toy target-reaching task.

mod common;

use gapsim_adapter::toy::TargetReaching;
use gapsim_adapter::Trainer;
use gapsim_env::rl::{AutoresetMode, VectorEnv};

/// 30 updates of 2,048 steps (61,440 steps, about a second). Baselines of the toy env
/// (`toy::tests::baseline_returns`): standing still returns -33.3, the optimal policy
/// -3.0; the untrained policy's training return is about -35. The deterministic policy
/// must close 90% of the gap between standing still and the optimum (return >= -6.0;
/// a bang-bang policy that oscillates around the target scores about -5.1, a policy
/// that reaches the target and brakes -3.0), and the stochastic training return of the
/// last updates must be within 20% (>= -9.1).
#[test]
fn ppo_learns_target_reaching() {
    let (still, optimal) = (-33.3, -3.0);
    let mut trainer = Trainer::new(common::toy_config(61_440), 1, 1).unwrap();
    let mut env = common::toy_env();
    let mut returns = Vec::new();
    trainer
        .train(&mut env, |_, stats| {
            returns.push(stats.mean_return.unwrap());
            Ok(())
        })
        .unwrap();
    assert_eq!(returns.len(), 30);
    assert!(returns[0] < -30.0, "untrained return {}", returns[0]);
    let deterministic = deterministic_return(&trainer, 1000, 12_345);
    assert!(
        deterministic >= optimal + 0.1 * (still - optimal),
        "deterministic return {deterministic}"
    );
    let last: f64 = returns[25..].iter().sum::<f64>() / 5.0;
    assert!(
        last >= optimal + 0.2 * (still - optimal),
        "training return {last}"
    );
}

/// Mean return of the trainer's deterministic policy over `envs` episodes of the toy env.
pub fn deterministic_return(trainer: &Trainer, envs: usize, seed: u64) -> f64 {
    let mut env = TargetReaching::new(envs, AutoresetMode::SameStep);
    let mut obs = env.reset(seed).unwrap().obs.to_vec();
    let mut actions = vec![0.0; envs];
    let mut sum = 0.0;
    for _ in 0..TargetReaching::EPISODE_LENGTH {
        trainer.mean_action(&obs, envs, &mut actions).unwrap();
        let view = env.step(&actions).unwrap();
        sum += view.finished.iter().map(|e| e.episode_return).sum::<f64>();
        obs.copy_from_slice(view.obs);
    }
    sum / envs as f64
}
