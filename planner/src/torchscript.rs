//! Planners exported by a user from Python as TorchScript (`torch.jit.script(...).save`),
//! run with libtorch through tch's `CModule`.
//!
//! # Contract
//!
//! `forward(self, data: Dict[str, Tensor]) -> Tensor`. `data` holds the 17 PlanTF input
//! tensors of one batch, named as the original pipeline names them (`agent.position`,
//! `map.valid_mask`, `current_state`, ...; see [`crate::batch::FIELDS`] and
//! docs/plantf.md for shapes and dtypes), built by gapsim's feature builder with the
//! default [`FeatureConfig`]. The result is the plan, (B, F, 3) float: x, y [m] and heading
//! [rad] in each scene's ego rear-axle frame at 0.1 s, 0.2 s, ... (F >= 1; PlanTF gives
//! 80). A tuple whose first element is that tensor, or a dict with the key
//! `output_trajectory`, is accepted too. The module runs in eval mode under `no_grad`, on
//! the CPU.

use std::path::{Path, PathBuf};

use tch::{CModule, IValue, Tensor};

use crate::batch::{Batch, FIELDS};
use crate::error::PlannerError;
use crate::features::FeatureConfig;
use crate::neural::PlanNetwork;

/// A TorchScript module that follows the contract above.
pub struct TorchScriptNetwork {
    module: CModule,
    path: PathBuf,
    features: FeatureConfig,
}

impl std::fmt::Debug for TorchScriptNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TorchScriptNetwork")
            .field("path", &self.path)
            .finish()
    }
}

impl TorchScriptNetwork {
    /// Loads the module saved at `path` (set to eval mode).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PlannerError> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(PlannerError::File {
                path,
                problem: "no such TorchScript file".to_owned(),
            });
        }
        let mut module = CModule::load(&path).map_err(|e| PlannerError::File {
            path: path.clone(),
            problem: format!("not a TorchScript module: {e}"),
        })?;
        module.set_eval();
        Ok(Self {
            module,
            path,
            features: FeatureConfig::default(),
        })
    }

    /// Runs the module on `batch`: the (B, F, 3) plan.
    pub fn forward(&self, batch: &Batch) -> Result<Tensor, PlannerError> {
        let dict = FIELDS
            .iter()
            .zip(batch.inputs())
            .map(|(&(name, _, _), t)| {
                (
                    IValue::String(name.to_owned()),
                    IValue::Tensor(t.shallow_clone()),
                )
            })
            .collect();
        let out = self
            .module
            .forward_is(&[IValue::GenericDict(dict)])
            .map_err(|e| self.error(format!("forward failed: {e}")))?;
        match out {
            IValue::Tensor(t) => Ok(t),
            IValue::Tuple(mut items) if !items.is_empty() => match items.swap_remove(0) {
                IValue::Tensor(t) => Ok(t),
                other => Err(self.error(format!(
                    "the first element of the returned tuple is a {}, expected a Tensor",
                    kind_of(&other)
                ))),
            },
            IValue::GenericDict(items) => items
                .into_iter()
                .find_map(|(k, v)| match (k, v) {
                    (IValue::String(k), IValue::Tensor(t)) if k == "output_trajectory" => Some(t),
                    _ => None,
                })
                .ok_or_else(|| {
                    self.error("the returned dict has no tensor `output_trajectory`".to_owned())
                }),
            other => Err(self.error(format!(
                "forward returned a {}, expected a (B, F, 3) Tensor",
                kind_of(&other)
            ))),
        }
    }

    fn error(&self, problem: String) -> PlannerError {
        PlannerError::File {
            path: self.path.clone(),
            problem,
        }
    }
}

impl PlanNetwork for TorchScriptNetwork {
    fn name(&self) -> &str {
        "torchscript"
    }

    fn feature_config(&self) -> &FeatureConfig {
        &self.features
    }

    fn plan_poses(&self, batch: &Batch) -> Result<Tensor, PlannerError> {
        self.forward(batch)
    }
}

/// The variant name of a TorchScript value (for error messages).
fn kind_of(v: &IValue) -> &'static str {
    match v {
        IValue::None => "None",
        IValue::Tensor(_) => "Tensor",
        IValue::Double(_) => "float",
        IValue::Int(_) => "int",
        IValue::Bool(_) => "bool",
        IValue::Tuple(_) => "tuple",
        IValue::String(_) => "str",
        IValue::GenericDict(_) => "dict",
        IValue::IntList(_)
        | IValue::DoubleList(_)
        | IValue::BoolList(_)
        | IValue::StringList(_)
        | IValue::TensorList(_)
        | IValue::GenericList(_) => "list",
        _ => "object",
    }
}
