//! Helpers shared by the integration tests.

use gapsim_adapter::toy::TargetReaching;
use gapsim_adapter::{LogStd, PpoConfig};
use gapsim_env::rl::AutoresetMode;

/// A small, fast run on the toy env: 32 envs x 64 steps = 2,048 steps per update, 4
/// minibatches of 512, 4 epochs, initial action std 1.
pub fn toy_config(total_steps: u64) -> PpoConfig {
    PpoConfig {
        total_steps,
        num_steps: 64,
        learning_rate: 3e-3,
        num_minibatches: 4,
        update_epochs: 4,
        seed: 11,
        // the toy task's actions span [-1, 1]: start with std 1
        log_std: LogStd::StateIndependent { init: 0.0 },
        // the toy's rewards are already of order 1
        norm_reward: false,
        ..PpoConfig::default()
    }
}

/// The toy env with 32 SameStep envs.
pub fn toy_env() -> TargetReaching {
    TargetReaching::new(32, AutoresetMode::SameStep)
}
