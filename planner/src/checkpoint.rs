//! PlanTF weight files: the original network's tensors by their original names
//! (`pos_emb.0.weight`, ..., BatchNorm running statistics included) in one safetensors file.
//!
//! Two kinds are read: a released checkpoint converted by
//! `scripts/convert_plantf_checkpoint.py` (or the conformance fixtures), which has no gapsim
//! header and is the paper's configuration; and gapsim's own training checkpoints, whose
//! `__metadata__` key `gapsim_plantf` holds a [`PlanTfHeader`] (network and feature
//! configuration, training state) and which add AdamW's moments under `optim.m.<name>` and
//! `optim.v.<name>`. Files are written atomically (temporary file, fsync, rename).

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, View};
use serde::{Deserialize, Serialize};
use tch::{nn::VarStore, Kind, Tensor};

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
        let (_, metadata) = SafeTensors::read_metadata(&bytes).map_err(|e| {
            bad(format!(
                "not a valid safetensors file (truncated or corrupt?): {e:?}"
            ))
        })?;
        let stored = metadata
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .cloned();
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
        let file = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| bad(format!("not a valid safetensors file: {e:?}")))?;
        let mut out = BTreeMap::new();
        for (name, view) in file.tensors() {
            let kind = match view.dtype() {
                Dtype::F32 => Kind::Float,
                Dtype::I64 => Kind::Int64,
                Dtype::BOOL => Kind::Bool,
                other => {
                    return Err(bad(format!(
                        "tensor `{name}` is {other:?}, expected F32 (or I64/BOOL)"
                    )))
                }
            };
            let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
            let t = Tensor::f_from_data_size(view.data(), &shape, kind)?;
            out.insert(name, t);
        }
        Ok(out)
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
        let mut raw: Vec<(String, RawTensor)> = Vec::new();
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, t) in vars.iter().chain(extra.iter()) {
            raw.push((name.clone(), RawTensor::from_tensor(t)?));
        }
        let json = serde_json::to_string(header)
            .map_err(|e| bad(format!("cannot encode the header: {e}")))?;
        let metadata = HashMap::from([(METADATA_KEY.to_owned(), json)]);
        let bytes =
            safetensors::serialize(raw.iter().map(|(n, r)| (n.as_str(), r)), &Some(metadata))
                .map_err(|e| bad(format!("cannot encode the tensors: {e:?}")))?;
        write_atomically(path, &bytes).map_err(|source| PlannerError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// A tensor's dtype (F32, or I64 for counters), shape and little-endian bytes.
struct RawTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl RawTensor {
    fn from_tensor(t: &Tensor) -> Result<Self, tch::TchError> {
        let t = t.f_to_device(tch::Device::Cpu)?.f_contiguous()?;
        let shape = t.size().iter().map(|&d| d as usize).collect();
        let flat = t.f_flatten(0, -1)?;
        Ok(if t.kind() == Kind::Int64 {
            let values = Vec::<i64>::try_from(&flat)?;
            Self {
                dtype: Dtype::I64,
                shape,
                bytes: values.iter().flat_map(|x| x.to_le_bytes()).collect(),
            }
        } else {
            let values = Vec::<f32>::try_from(&flat.f_to_kind(Kind::Float)?)?;
            Self {
                dtype: Dtype::F32,
                shape,
                bytes: values.iter().flat_map(|x| x.to_le_bytes()).collect(),
            }
        })
    }
}

impl View for &RawTensor {
    fn dtype(&self) -> Dtype {
        self.dtype
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }

    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Writes `bytes` to a temporary file beside `path`, fsyncs it and renames it to `path`.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}
