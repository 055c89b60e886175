//! The checkpoint file: one safetensors file holding a whole training run.
//!
//! Tensors (f32, little-endian): the policy's variables under their
//! [`ActorCritic`] names (so `VarStore::load` reads the weights
//! directly, and Python's `safetensors.safe_open` too), and Adam's moments under
//! `adam.m.<name>` and `adam.v.<name>`. The safetensors `__metadata__` entry
//! `gapsim_adapter` holds the [`CheckpointHeader`] as JSON: format, sizes, the caller's
//! observation layout and free-form metadata, the config, the observation normaliser (f64,
//! written exactly), the update counter and Adam's step count.
//!
//! Files are written atomically: to a temporary file in the same directory, fsynced, then
//! renamed over the target, and the directory fsynced; a crash leaves either the old or
//! the new checkpoint. Reading validates everything and returns an error naming the file
//! for a missing, truncated or corrupt file, a different observation layout, or tensors
//! of the wrong name or shape; it never panics on a bad file.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::config::PpoConfig;
use crate::normalizer::ObsNormalizer;
use crate::policy::ActorCritic;
use crate::{init_rng, AdapterError};

/// Everything in a checkpoint besides the tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointHeader {
    /// [`CheckpointHeader::FORMAT`].
    pub format: String,
    /// Length of an observation row.
    pub obs_size: usize,
    /// Length of an action row.
    pub action_size: usize,
    /// The caller's description of the observation layout (checked on load).
    pub observation_layout: String,
    /// The run's hyperparameters (they also define the network's shapes).
    pub config: PpoConfig,
    /// The observation statistics.
    pub normalizer: ObsNormalizer,
    /// The discounted-return statistics of reward scaling (when `config.norm_reward`).
    #[serde(default)]
    pub reward_normalizer: Option<ObsNormalizer>,
    /// Updates done.
    pub updates_done: u64,
    /// Env steps done.
    pub global_step: u64,
    /// Adam's step count.
    pub adam_step: u64,
    /// Free-form metadata of the caller (git revision, env config, ...).
    pub meta: serde_json::Value,
}

impl CheckpointHeader {
    /// The format tag of this version of the file.
    pub const FORMAT: &'static str = "gapsim-adapter-checkpoint/1";
}

/// A checkpoint read from a file: its header and its (CPU) tensors by name.
#[derive(Debug)]
pub struct Checkpoint {
    /// The header.
    pub header: CheckpointHeader,
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl Checkpoint {
    /// Name prefix of Adam's first moments.
    pub const ADAM_M: &'static str = "adam.m.";
    /// Name prefix of Adam's second moments.
    pub const ADAM_V: &'static str = "adam.v.";
    /// The safetensors metadata key of the header.
    pub const METADATA_KEY: &'static str = "gapsim_adapter";

    /// Writes `header` and `tensors` (float tensors on any device) to `path` atomically.
    pub fn write(
        path: &Path,
        header: &CheckpointHeader,
        tensors: &[(String, Tensor)],
    ) -> Result<(), AdapterError> {
        let bad = |problem: String| AdapterError::Checkpoint {
            path: path.to_path_buf(),
            problem,
        };
        let json = serde_json::to_string(header)
            .map_err(|e| bad(format!("cannot encode the header: {e}")))?;
        let metadata = HashMap::from([(Self::METADATA_KEY.to_string(), json)]);
        let float: Vec<(&str, Tensor)> = tensors
            .iter()
            .map(|(name, t)| Ok((name.as_str(), t.f_to_kind(Kind::Float)?)))
            .collect::<Result<_, tch::TchError>>()?;
        let bytes = gapsim_tensorfile::serialize(float.iter().map(|(n, t)| (*n, t)), metadata)
            .map_err(|e| bad(format!("cannot encode the tensors: {e}")))?;
        gapsim_env::atomic_file::write(path, &bytes).map_err(|source| AdapterError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads and validates the checkpoint at `path`, which must have been trained on
    /// observations of `expected_layout`.
    pub fn read(path: &Path, expected_layout: &str) -> Result<Self, AdapterError> {
        Self::from_bytes(&read_file(path)?, path, Some(expected_layout))
    }

    /// Parses and validates a checkpoint held in memory (`path` names it in errors); with
    /// `expected_layout`, its observation layout must be that one.
    pub fn from_bytes(
        bytes: &[u8],
        path: &Path,
        expected_layout: Option<&str>,
    ) -> Result<Self, AdapterError> {
        let bad = |problem: String| AdapterError::Checkpoint {
            path: path.to_path_buf(),
            problem,
        };
        let json = gapsim_tensorfile::metadata_entry(bytes, Self::METADATA_KEY)
            .map_err(|e| bad(e.to_string()))?
            .ok_or_else(|| {
                bad(format!(
                    "not a gapsim adapter checkpoint (no `{}` metadata)",
                    Self::METADATA_KEY
                ))
            })?;
        let header: CheckpointHeader =
            serde_json::from_str(&json).map_err(|e| bad(format!("invalid header: {e}")))?;
        if header.format != CheckpointHeader::FORMAT {
            return Err(bad(format!(
                "format `{}`, this version reads `{}`",
                header.format,
                CheckpointHeader::FORMAT
            )));
        }
        if let Some(expected) = expected_layout.filter(|&e| e != header.observation_layout) {
            return Err(AdapterError::LayoutMismatch {
                path: path.to_path_buf(),
                stored: header.observation_layout,
                expected: expected.to_string(),
            });
        }
        header
            .config
            .validate()
            .map_err(|e| bad(format!("invalid config: {e}")))?;
        if header.obs_size == 0 || header.action_size == 0 {
            return Err(bad("observation and action sizes must be positive".into()));
        }
        if header
            .reward_normalizer
            .as_ref()
            .is_some_and(|r| !r.is_valid() || r.size() != 1)
        {
            return Err(bad(
                "invalid reward normaliser (expected 1 finite component)".into(),
            ));
        }
        if !header.normalizer.is_valid() || header.normalizer.size() != header.obs_size {
            return Err(bad(format!(
                "invalid observation normaliser (expected {} finite components)",
                header.obs_size
            )));
        }

        let tensors = gapsim_tensorfile::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
        if let Some((name, t)) = tensors.iter().find(|(_, t)| t.kind() != Kind::Float) {
            return Err(bad(format!(
                "tensor `{name}` is {:?}, expected F32",
                t.kind()
            )));
        }
        Ok(Self {
            header,
            path: path.to_path_buf(),
            tensors,
        })
    }

    /// The file the checkpoint was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The tensors not taken yet, by name.
    pub fn tensors(&self) -> &BTreeMap<String, Tensor> {
        &self.tensors
    }

    fn error(&self, problem: String) -> AdapterError {
        AdapterError::Checkpoint {
            path: self.path.clone(),
            problem,
        }
    }

    /// Checks that tensor `name` is there (not taken yet) with shape `shape`.
    fn check_tensor(&self, name: &str, shape: &[i64]) -> Result<(), AdapterError> {
        match self.tensors.get(name) {
            None => Err(self.error(format!("tensor `{name}` is missing"))),
            Some(t) if t.size() != shape => Err(self.error(format!(
                "tensor `{name}` has shape {:?}, the config implies {shape:?}",
                t.size()
            ))),
            Some(_) => Ok(()),
        }
    }

    /// Removes and returns tensor `name`, checking its shape.
    pub fn take_tensor(&mut self, name: &str, shape: &[i64]) -> Result<Tensor, AdapterError> {
        self.check_tensor(name, shape)?;
        self.tensors
            .remove(name)
            .ok_or_else(|| self.error(format!("tensor `{name}` is missing")))
    }

    /// Builds the actor-critic the header describes on `device` and takes its weights.
    /// The stored tensors' shapes are checked against the header first, so that a header
    /// that does not fit them is refused before the network is allocated.
    pub fn take_policy(&mut self, device: Device) -> Result<ActorCritic, AdapterError> {
        let h = &self.header;
        for (name, shape) in ActorCritic::parameter_shapes(
            h.obs_size,
            h.action_size,
            &h.config.hidden,
            h.config.log_std,
        ) {
            self.check_tensor(&name, &shape)?;
        }
        let policy = ActorCritic::new(
            h.obs_size,
            h.action_size,
            &h.config.hidden,
            h.config.log_std,
            device,
            &mut init_rng(h.config.seed),
        )?;
        for (name, mut var) in policy.named_parameters() {
            let saved = self.take_tensor(&name, &var.size())?;
            tch::no_grad(|| var.f_copy_(&saved))?;
        }
        Ok(policy)
    }

    /// Fails if tensors remain that nobody took (a file from another network).
    pub fn expect_no_more_tensors(&self) -> Result<(), AdapterError> {
        match self.tensors.keys().next() {
            None => Ok(()),
            Some(name) => Err(AdapterError::Checkpoint {
                path: self.path.clone(),
                problem: format!(
                    "unexpected tensor `{name}` (the config does not describe this network)"
                ),
            }),
        }
    }
}

/// The bytes of the file at `path`.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, AdapterError> {
    std::fs::read(path).map_err(|source| AdapterError::Io {
        path: path.to_path_buf(),
        source,
    })
}
