//! The trained policy as a deterministic controller: observation in, action out.

use std::path::Path;

use tch::{Device, Tensor};

use crate::checkpoint::Checkpoint;
use crate::normalizer::ObsNormalizer;
use crate::policy::ActorCritic;
use crate::AdapterError;

/// A policy loaded from a checkpoint for inference: normalises observations with the
/// saved statistics and returns the Gaussian's mean clipped to [-1, 1], on the CPU,
/// without gradients. The same observations give bit-identical actions to the trainer's
/// [`mean_action`](crate::Trainer::mean_action) at the time of the save.
pub struct InferencePolicy {
    policy: ActorCritic,
    normalizer: ObsNormalizer,
    observation_layout: String,
    meta: serde_json::Value,
}

impl InferencePolicy {
    /// Loads the policy of the checkpoint at `path`, which must have been trained on
    /// observations of `expected_layout` (Adam's state in the file is not needed, and
    /// not read into tensors of the policy).
    pub fn load(path: impl AsRef<Path>, expected_layout: &str) -> Result<Self, AdapterError> {
        Self::from_checkpoint(Checkpoint::read(path.as_ref(), expected_layout)?)
    }

    /// The policy of a checkpoint already read.
    pub fn from_checkpoint(mut checkpoint: Checkpoint) -> Result<Self, AdapterError> {
        let policy = checkpoint.take_policy(Device::Cpu)?;
        let header = checkpoint.header;
        Ok(Self {
            policy,
            normalizer: header.normalizer,
            observation_layout: header.observation_layout,
            meta: header.meta,
        })
    }

    /// Length of an observation row.
    pub fn obs_size(&self) -> usize {
        self.policy.obs_size()
    }

    /// Length of an action row.
    pub fn action_size(&self) -> usize {
        self.policy.action_size()
    }

    /// The observation layout the policy was trained on.
    pub fn observation_layout(&self) -> &str {
        &self.observation_layout
    }

    /// The caller's metadata saved with the checkpoint.
    pub fn meta(&self) -> &serde_json::Value {
        &self.meta
    }

    /// Writes the actions of `n` observation rows (`obs`, `n * obs_size`, row-major) to
    /// `out` (`n * action_size`).
    pub fn act(&self, obs: &[f32], n: usize, out: &mut [f32]) -> Result<(), AdapterError> {
        deterministic_actions(&self.policy, &self.normalizer, obs, n, out)
    }
}

/// Normalises `n` rows of `obs`, runs the mean action and writes it, clipped to [-1, 1],
/// to `out`.
pub(crate) fn deterministic_actions(
    policy: &ActorCritic,
    normalizer: &ObsNormalizer,
    obs: &[f32],
    n: usize,
    out: &mut [f32],
) -> Result<(), AdapterError> {
    let (o, a) = (policy.obs_size(), policy.action_size());
    for (what, expected, got) in [
        ("observation values", n * o, obs.len()),
        ("action values", n * a, out.len()),
    ] {
        if expected != got {
            return Err(AdapterError::Shape {
                what,
                expected,
                got,
            });
        }
    }
    if let Some(k) = obs.iter().position(|x| !x.is_finite()) {
        return Err(AdapterError::NonFinite {
            what: "observation",
            env: k / o,
            component: k % o,
            value: obs[k],
        });
    }
    let mut normalized = vec![0.0; obs.len()];
    normalizer.normalize(obs, &mut normalized);
    let input = Tensor::f_from_slice(&normalized)?
        .f_view([n as i64, o as i64])?
        .f_to_device(policy.device())?;
    policy.mean_action(&input)?.f_copy_data(out, n * a)?;
    for x in out.iter_mut() {
        *x = x.clamp(-1.0, 1.0);
    }
    Ok(())
}
