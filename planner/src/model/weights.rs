//! Loading and saving the network's variables as safetensors files keyed by the original
//! `state_dict` names (218 tensors for the released model: parameters and buffers,
//! including the two BatchNorm `num_batches_tracked` I64 scalars).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use tch::{nn, Tensor};

use crate::error::PlannerError;

fn file_err(path: &Path, problem: String) -> PlannerError {
    PlannerError::File {
        path: path.to_path_buf(),
        problem,
    }
}

/// Loads every variable of `vs` from the safetensors file at `path`, by name.
///
/// The file must hold exactly the var store's names: a missing key, an unexpected extra key,
/// a shape mismatch or a dtype that cannot hold the variable (a float file tensor for the
/// I64 `num_batches_tracked` or the reverse) is a [`PlannerError::File`] naming the key (and
/// both shapes). Float tensors are converted to the variable's float kind. Nothing is
/// written unless every key fits.
pub fn load_weights(vs: &mut nn::VarStore, path: impl AsRef<Path>) -> Result<(), PlannerError> {
    let path = path.as_ref();
    if !path.exists() {
        return Err(file_err(path, "no such file".to_owned()));
    }
    let file: HashMap<String, Tensor> = Tensor::read_safetensors(path)
        .map_err(|e| file_err(path, format!("cannot read safetensors: {e}")))?
        .into_iter()
        .collect();
    let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();

    let missing: Vec<String> = vars
        .iter()
        .filter(|(k, _)| !file.contains_key(*k))
        .map(|(k, v)| format!("`{k}` {:?}", v.size()))
        .collect();
    if !missing.is_empty() {
        return Err(file_err(
            path,
            format!(
                "{} key(s) of the network missing from the file: {}",
                missing.len(),
                missing.join(", ")
            ),
        ));
    }
    let mut unexpected: Vec<String> = file
        .iter()
        .filter(|(k, _)| !vars.contains_key(*k))
        .map(|(k, v)| format!("`{k}` {:?}", v.size()))
        .collect();
    if !unexpected.is_empty() {
        unexpected.sort();
        return Err(file_err(
            path,
            format!(
                "{} unexpected key(s) in the file: {}",
                unexpected.len(),
                unexpected.join(", ")
            ),
        ));
    }
    for (name, var) in &vars {
        let src = &file[name];
        if src.size() != var.size() {
            return Err(file_err(
                path,
                format!(
                    "key `{name}`: shape {:?} in the file, the network expects {:?}",
                    src.size(),
                    var.size()
                ),
            ));
        }
        if src.is_floating_point() != var.is_floating_point() {
            return Err(file_err(
                path,
                format!(
                    "key `{name}`: dtype {:?} in the file, the network expects {:?}",
                    src.kind(),
                    var.kind()
                ),
            ));
        }
    }
    tch::no_grad(|| -> Result<(), PlannerError> {
        for (name, var) in &vars {
            var.shallow_clone()
                .f_copy_(&file[name].to_device(var.device()))
                .map_err(|e| file_err(path, format!("key `{name}`: {e}")))?;
        }
        Ok(())
    })
}

/// Writes every variable of `vs` (parameters and buffers) to a safetensors file at `path`,
/// keyed by its var-store name (the original `state_dict` names for a [`super::PlanTf`]
/// built on the root path), so that [`load_weights`] reads it back bit for bit.
pub fn save_weights(vs: &nn::VarStore, path: impl AsRef<Path>) -> Result<(), PlannerError> {
    let path = path.as_ref();
    let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
    let tensors: Vec<(String, Tensor)> = vars
        .into_iter()
        .map(|(k, v)| (k, v.detach().to_device(tch::Device::Cpu).contiguous()))
        .collect();
    Tensor::write_safetensors(&tensors, path)
        .map_err(|e| file_err(path, format!("cannot write safetensors: {e}")))
}
