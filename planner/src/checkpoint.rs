//! PlanTF weight files: the original network's tensors by their original names
//! (`pos_emb.0.weight`, ..., BatchNorm running statistics included) in one safetensors file.
//!
//! Two kinds are read: a released checkpoint converted by
//! `scripts/convert_plantf_checkpoint.py` (or the conformance fixtures), which has no gapsim
//! header and is the paper's configuration; and gapsim's own training checkpoints, whose
//! `__metadata__` key `gapsim_plantf` holds a [`PlanTfHeader`] (network and feature
//! configuration, training state) and which add AdamW's moments under `optim.m.<name>` and
//! `optim.v.<name>`. Files are written atomically (temporary file, fsync, rename).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{nn::VarStore, Tensor};

use crate::config::PlanTfConfig;
use crate::error::PlannerError;
use crate::features::FeatureConfig;

/// The metadata key of gapsim's header.
pub const METADATA_KEY: &str = "gapsim_plantf";
/// Name prefix of AdamW's first moments.
pub const OPTIM_M: &str = "optim.m.";
/// Name prefix of AdamW's second moments.
pub const OPTIM_V: &str = "optim.v.";

/// What gapsim stores beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanTfHeader {
    /// `gapsim-plantf/1`.
    pub format: String,
    /// The network.
    pub model: PlanTfConfig,
    /// The features it was trained on.
    pub features: FeatureConfig,
    /// Training state (config, progress), opaque to the planner.
    #[serde(default)]
    pub training: Option<serde_json::Value>,
}

impl PlanTfHeader {
    /// The format tag of this version.
    pub const FORMAT: &'static str = "gapsim-plantf/1";

    /// A header for `model` trained on `features`.
    pub fn new(model: PlanTfConfig, features: FeatureConfig) -> Self {
        Self {
            format: Self::FORMAT.to_owned(),
            model,
            features,
            training: None,
        }
    }
}

/// A weights file read into memory (cheap to share: networks are built from it on demand).
#[derive(Debug, Clone)]
pub struct WeightsFile {
    path: PathBuf,
    bytes: Vec<u8>,
    header: PlanTfHeader,
    gapsim: bool,
}

impl WeightsFile {
    /// Reads and checks `path` (a valid safetensors file; a gapsim header if present).
    pub fn read(path: impl AsRef<Path>) -> Result<Self, PlannerError> {
        let path = path.as_ref().to_path_buf();
        let bytes = std::fs::read(&path).map_err(|source| PlannerError::Io {
            path: path.clone(),
            source,
        })?;
        Self::from_bytes(bytes, path)
    }

    /// Parses a file held in memory (`path` names it in errors).
    pub fn from_bytes(bytes: Vec<u8>, path: PathBuf) -> Result<Self, PlannerError> {
        let bad = |problem: String| PlannerError::File {
            path: path.clone(),
            problem,
        };
        let stored = gapsim_tensorfile::metadata_entry(&bytes, METADATA_KEY)
            .map_err(|e| bad(e.to_string()))?;
        let (header, gapsim) = match stored {
            Some(json) => {
                let header: PlanTfHeader = serde_json::from_str(&json)
                    .map_err(|e| bad(format!("invalid `{METADATA_KEY}` header: {e}")))?;
                if header.format != PlanTfHeader::FORMAT {
                    return Err(bad(format!(
                        "format `{}`, this version reads `{}`",
                        header.format,
                        PlanTfHeader::FORMAT
                    )));
                }
                header
                    .model
                    .validate()
                    .map_err(|e| bad(format!("invalid network config: {e}")))?;
                (header, true)
            }
            None => (
                PlanTfHeader::new(PlanTfConfig::paper(), FeatureConfig::default()),
                false,
            ),
        };
        Ok(Self {
            path,
            bytes,
            header,
            gapsim,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header (the paper's configuration for a file without one).
    pub fn header(&self) -> &PlanTfHeader {
        &self.header
    }

    /// Whether the file is a gapsim checkpoint (it has a header).
    pub fn is_gapsim_checkpoint(&self) -> bool {
        self.gapsim
    }

    /// Every tensor of the file, by name, on the CPU (F32, I64 and BOOL tensors).
    pub fn tensors(&self) -> Result<BTreeMap<String, Tensor>, PlannerError> {
        let bad = |problem: String| PlannerError::File {
            path: self.path.clone(),
            problem,
        };
        gapsim_tensorfile::deserialize(&self.bytes).map_err(|e| bad(e.to_string()))
    }

    /// Copies the network's tensors into `vs` by name (buffers included: BatchNorm running
    /// statistics and `num_batches_tracked`). Every variable of `vs` must be in the file
    /// with its shape and dtype; the file may hold AdamW moments beside them, but no other
    /// tensor.
    pub fn load_into(&self, vs: &VarStore) -> Result<(), PlannerError> {
        let bad = |problem: String| PlannerError::File {
            path: self.path.clone(),
            problem,
        };
        let mut tensors = self.tensors()?;
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, mut var) in vars {
            let saved = tensors.remove(&name).ok_or_else(|| {
                bad(format!(
                    "tensor `{name}` {:?} is missing (is this a PlanTF weights file of this configuration?)",
                    var.size()
                ))
            })?;
            if saved.size() != var.size() || saved.kind() != var.kind() {
                return Err(bad(format!(
                    "tensor `{name}` is {:?} {:?}, the network expects {:?} {:?}",
                    saved.kind(),
                    saved.size(),
                    var.kind(),
                    var.size()
                )));
            }
            tch::no_grad(|| var.f_copy_(&saved.to_device(var.device())))?;
        }
        let unexpected = tensors
            .keys()
            .find(|k| !(k.starts_with(OPTIM_M) || k.starts_with(OPTIM_V)));
        if let Some(name) = unexpected {
            return Err(bad(format!(
                "unexpected tensor `{name}` (the configuration {} does not have it)",
                if self.gapsim {
                    "in the file's header"
                } else {
                    "of the released PlanTF"
                }
            )));
        }
        Ok(())
    }

    /// Writes `vs`'s variables (and `extra` tensors, e.g. optimiser moments) with `header` to
    /// `path` atomically.
    pub fn write(
        path: &Path,
        header: &PlanTfHeader,
        vs: &VarStore,
        extra: &[(String, Tensor)],
    ) -> Result<(), PlannerError> {
        let bad = |problem: String| PlannerError::File {
            path: path.to_path_buf(),
            problem,
        };
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let json = serde_json::to_string(header)
            .map_err(|e| bad(format!("cannot encode the header: {e}")))?;
        let metadata = HashMap::from([(METADATA_KEY.to_owned(), json)]);
        let tensors = vars
            .iter()
            .chain(extra.iter())
            .map(|(n, t)| (n.as_str(), t));
        let bytes = gapsim_tensorfile::serialize(tensors, metadata)
            .map_err(|e| bad(format!("cannot encode the tensors: {e}")))?;
        gapsim_env::atomic_file::write(path, &bytes).map_err(|source| PlannerError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}
