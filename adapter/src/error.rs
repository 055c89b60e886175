//! The crate's error type.

use std::path::PathBuf;

use gapsim_env::rl::RlError;
use thiserror::Error;

/// Everything that can go wrong while training, saving, loading or running a policy.
#[derive(Debug, Error)]
pub enum AdapterError {
    /// The environment rejected a call.
    #[error("environment: {0}")]
    Env(#[from] RlError),
    /// The trainer needs [`AutoresetMode::SameStep`](gapsim_env::rl::AutoresetMode::SameStep).
    #[error("the PPO trainer needs an env in autoreset mode SameStep, this one uses {0}")]
    AutoresetMode(&'static str),
    /// A buffer or an environment does not have the size the policy was built for.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// What has the wrong size.
        what: &'static str,
        /// The size expected.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// An observation or reward from the environment is NaN or infinite.
    #[error("{what} of env {env} (component {component}) is not finite: {value}")]
    NonFinite {
        /// `observation`, `final observation` or `reward`.
        what: &'static str,
        /// Env index.
        env: usize,
        /// Component index in the row.
        component: usize,
        /// The value.
        value: f32,
    },
    /// A configuration value is invalid.
    #[error("PPO config: `{field}` {problem}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A libtorch call failed.
    #[error("torch: {0}")]
    Torch(#[from] tch::TchError),
    /// Adam's saved state does not fit the policy.
    #[error(transparent)]
    Optim(#[from] gapsim_optim::OptimError),
    /// A checkpoint file cannot be read or written.
    #[error("checkpoint {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A checkpoint file is malformed (corrupt, truncated, inconsistent).
    #[error("checkpoint {}: {problem}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A checkpoint was trained on another observation layout.
    #[error(
        "checkpoint {}: observation layout mismatch: the checkpoint has `{stored}`, the caller expects `{expected}`",
        path.display()
    )]
    LayoutMismatch {
        /// The file.
        path: PathBuf,
        /// The layout stored in the checkpoint.
        stored: String,
        /// The layout the caller expects.
        expected: String,
    },
    /// Rollout parts collected elsewhere do not fit the trainer (or are malformed).
    #[error("rollout parts: {0}")]
    Rollout(String),
}
