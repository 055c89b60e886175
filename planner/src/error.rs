//! The crate's error type.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while building features, loading, training or running a
/// learned planner.
#[derive(Debug, Error)]
pub enum PlannerError {
    /// A libtorch call failed.
    #[error("torch: {0}")]
    Torch(#[from] tch::TchError),
    /// The optimiser's state does not fit the network.
    #[error(transparent)]
    Optim(#[from] gapsim_optim::OptimError),
    /// A file cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A weights, checkpoint or fixture file is malformed or does not fit the network.
    #[error("{}: {problem}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A batch tensor is missing or has the wrong shape or dtype.
    #[error("batch field `{field}`: {problem}")]
    Batch {
        /// The field, as the original pipeline names it (`agent.position`).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A configuration value is invalid.
    #[error("config: `{field}` {problem}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A scenario cannot give a sample (too short a log, no ego future, ...).
    #[error("scenario {scenario}: {problem}")]
    Scenario {
        /// The scenario's name.
        scenario: String,
        /// What is wrong.
        problem: String,
    },
}
