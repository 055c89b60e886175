//! gapsim-adapter: the RL adapter, a PPO policy (native tch) that turns the planner's
//! trajectory, as the env observes it, into control commands (longitudinal
//! acceleration, steering rate).
//!
//! The trainer drives any [`gapsim_env::rl::VectorEnv`]; the readable core is in
//! [`ppo`], after CleanRL's `ppo_continuous_action.py`.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`PpoConfig`] with the [`paper`](PpoConfig::paper) and [`default`](PpoConfig::default) presets |
//! | [`normalizer`] | running mean/variance of observations (f64, parallel Welford), saved with the model |
//! | [`policy`] | [`ActorCritic`]: tanh MLP actor (Gaussian mean, log std parameter or head) and critic, orthogonal init |
//! | [`gae`] | generalized advantage estimation on slices, with truncation bootstrapping |
//! | [`ppo`] | [`Trainer`]: rollout, update (Adam of `gapsim-optim`), train loop, [`UpdateStats`], save/load |
//! | [`rollout_part`] | [`RolloutPart`]: one worker's share of an update's rollout, for training with rollouts collected in other processes |
//! | [`checkpoint`] | the single-file, atomically written, validated checkpoint format |
//! | [`inference`] | [`InferencePolicy`]: a checkpoint as a deterministic batched controller |
//! | [`toy`] | a 1-D target-reaching env for tests and benchmarks |
//! | [`tracker`] | [`RlAdapter`]: a checkpoint as a `Tracker` of the closed-loop simulator (`--tracker rl:PATH`) |
//!
//! # Determinism and resume
//!
//! - Update `u` calls `env.reset(s_u)` first, with `s_u` the first draw of a ChaCha8 RNG
//!   seeded with `config.seed` on stream `u`; the same RNG then draws the action noise and
//!   the minibatch permutations. Torch's global generator is never used: the initial
//!   weights come from stream `u64::MAX` of the same seed.
//! - An update is therefore a pure function of the seed, `u` and the trainer's state:
//!   weights, Adam's moments and step count, the observation normaliser, the update and
//!   step counters. A checkpoint stores all of it (the normaliser's f64 exactly), so
//!   `K` updates, save, load, `M` updates equals `K + M` updates, bit for bit, as the tests
//!   check. The env must be deterministic given its reset seed.
//! - This holds on the CPU with the same `num_threads` (libtorch's reductions depend on
//!   the thread count) and the same libtorch build. On CUDA the code path is the same but
//!   cuBLAS does not promise bit-exact results.
//! - Only [`AutoresetMode::SameStep`](gapsim_env::rl::AutoresetMode::SameStep) envs are
//!   accepted. A truncated step is bootstrapped with V(final observation); the end of the
//!   rollout with V(next observation); a terminated step with nothing.
//!
//! Tensor arithmetic past the shape checks of the public methods uses tch's panicking
//! operators (they cannot fail on shapes there); everything that reads files or
//! caller-supplied data uses the fallible `f_` functions and returns [`AdapterError`].

#![warn(missing_docs)]

pub mod checkpoint;
pub mod config;
pub mod error;
pub mod gae;
pub mod inference;
pub mod normalizer;
pub mod policy;
pub mod ppo;
pub mod rollout_part;
pub mod toy;
pub mod tracker;

pub use checkpoint::{Checkpoint, CheckpointHeader};
pub use config::{DeviceChoice, LogStd, PpoConfig};
pub use error::AdapterError;
pub use inference::InferencePolicy;
pub use normalizer::ObsNormalizer;
pub use policy::ActorCritic;
pub use ppo::{Trainer, UpdateStats, UpdateTiming};
pub use rollout_part::RolloutPart;
pub use tracker::{AdapterCheckpoint, RlAdapter};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The RNG of stream `stream` of `seed` (update `u` uses stream `u`).
pub(crate) fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Words of a stream that each rollout worker owns: worker `w` draws from word
/// `w * WORKER_WORDS` of the update's stream on (2^60 words, more than any rollout draws).
const WORKER_WORDS: u128 = 1 << 60;

/// The RNG of worker `worker`'s rollout in update `update`: the update's stream, from the
/// worker's own offset (worker 0: the stream itself, as a single-process update draws).
pub(crate) fn worker_rng(seed: u64, update: u64, worker: u32) -> ChaCha8Rng {
    let mut rng = stream_rng(seed, update);
    rng.set_word_pos(u128::from(worker) * WORKER_WORDS);
    rng
}

/// The RNG of the initial weights.
pub(crate) fn init_rng(seed: u64) -> ChaCha8Rng {
    stream_rng(seed, u64::MAX)
}
