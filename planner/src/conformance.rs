//! Checks the network against the original PlanTF's golden fixtures
//! (`shared/plantf_conformance`): for every `<stem>_weights.safetensors` it builds the
//! released network ([`PlanTfConfig::paper`]), loads the weights by name, runs the inputs
//! in eval mode under `no_grad` and compares with `<stem>_outputs.safetensors` (and, when
//! present, `<stem>_intermediates.safetensors`).
//!
//! The inputs of a stem are `<stem>_inputs.safetensors`, or else those of the longest stem
//! prefix (`plantf_seed1_perturbed` uses `plantf_seed1_inputs`).

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use tch::{nn, Device, Kind, Tensor};

use crate::batch::Batch;
use crate::config::PlanTfConfig;
use crate::error::PlannerError;
use crate::model::{load_weights, ModelOutput, PlanTf};

/// Largest allowed absolute difference of any output element.
pub const TOLERANCE: f64 = 1e-4;

/// Comparison of one tensor with its golden value.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorDiff {
    /// Key in the golden file (`trajectory`, `encoder_blocks.0:out`, ...).
    pub name: String,
    /// Shape of the golden tensor.
    pub shape: Vec<i64>,
    /// Largest absolute element difference (infinite for a shape mismatch, NaN when the
    /// port produced NaN).
    pub max_abs_diff: f64,
    /// `max_abs_diff <= TOLERANCE` (false for NaN).
    pub within: bool,
}

/// Result for one weights file.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseReport {
    /// The weights file.
    pub weights: PathBuf,
    /// The inputs file used.
    pub inputs: PathBuf,
    /// The four outputs (`trajectory`, `probability`, `prediction`, `output_trajectory`).
    pub outputs: Vec<TensorDiff>,
    /// The intermediates found in both the fixture and the port (debugging aid; the
    /// tolerance is reported but not required).
    pub intermediates: Vec<TensorDiff>,
    /// Intermediates of the fixture that the port does not record.
    pub unmatched_intermediates: Vec<String>,
}

impl CaseReport {
    /// Every output within [`TOLERANCE`].
    pub fn passed(&self) -> bool {
        !self.outputs.is_empty() && self.outputs.iter().all(|d| d.within)
    }
}

/// The results for every weights file of a fixture directory.
#[derive(Debug, Clone, PartialEq)]
pub struct ConformanceReport {
    /// The fixture directory.
    pub dir: PathBuf,
    /// One entry per weights file, sorted by file name.
    pub cases: Vec<CaseReport>,
}

impl ConformanceReport {
    /// At least one case, and every output of every case within [`TOLERANCE`].
    pub fn passed(&self) -> bool {
        !self.cases.is_empty() && self.cases.iter().all(CaseReport::passed)
    }
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn write_rows(f: &mut fmt::Formatter<'_>, rows: &[TensorDiff]) -> fmt::Result {
    for d in rows {
        writeln!(
            f,
            "  {:<58} {:<18} {:>10.3e}  {}",
            d.name,
            format!("{:?}", d.shape),
            d.max_abs_diff,
            if d.within { "ok" } else { "FAIL" }
        )?;
    }
    Ok(())
}

impl fmt::Display for ConformanceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "PlanTF conformance, {} (tolerance {TOLERANCE:e})",
            self.dir.display()
        )?;
        for case in &self.cases {
            writeln!(
                f,
                "{} (inputs {}): {}",
                file_name(&case.weights),
                file_name(&case.inputs),
                if case.passed() { "PASS" } else { "FAIL" }
            )?;
            writeln!(
                f,
                "  {:<58} {:<18} {:>10}  within",
                "output", "shape", "max|diff|"
            )?;
            write_rows(f, &case.outputs)?;
            if !case.intermediates.is_empty() {
                writeln!(f, "  intermediates:")?;
                write_rows(f, &case.intermediates)?;
            }
            if !case.unmatched_intermediates.is_empty() {
                writeln!(
                    f,
                    "  not recorded by the port: {}",
                    case.unmatched_intermediates.join(", ")
                )?;
            }
        }
        Ok(())
    }
}

fn file_err(path: &Path, problem: String) -> PlannerError {
    PlannerError::File {
        path: path.to_path_buf(),
        problem,
    }
}

/// Reads a safetensors file into a name -> tensor map.
pub fn read_tensors(path: &Path) -> Result<HashMap<String, Tensor>, PlannerError> {
    Ok(Tensor::read_safetensors(path)
        .map_err(|e| file_err(path, format!("cannot read safetensors: {e}")))?
        .into_iter()
        .collect())
}

/// Reads a fixture inputs file into a [`Batch`] (extra keys such as `origin` are ignored).
pub fn read_batch(path: &Path) -> Result<Batch, PlannerError> {
    Batch::from_named(read_tensors(path)?).map_err(|e| match e {
        e @ PlannerError::File { .. } => e,
        other => file_err(path, other.to_string()),
    })
}

/// Compares `actual` with `expected` element-wise.
pub fn compare(name: &str, actual: &Tensor, expected: &Tensor) -> TensorDiff {
    let shape = expected.size();
    let max_abs_diff = if actual.size() != shape {
        f64::INFINITY
    } else if shape.iter().product::<i64>() == 0 {
        0.0
    } else {
        (actual.to_kind(Kind::Double) - expected.to_kind(Kind::Double))
            .abs()
            .max()
            .double_value(&[])
    };
    TensorDiff {
        name: name.to_owned(),
        shape,
        max_abs_diff,
        within: max_abs_diff <= TOLERANCE,
    }
}

/// The `<stem>_weights.safetensors` files of `dir`, sorted.
fn weight_files(dir: &Path) -> Result<Vec<(String, PathBuf)>, PlannerError> {
    let entries = std::fs::read_dir(dir).map_err(|source| PlannerError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| PlannerError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(stem) = name.strip_suffix("_weights.safetensors") {
            out.push((stem.to_owned(), entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// The inputs file for `stem`: its own, or that of the longest stem prefix (at a `_`).
fn inputs_for(dir: &Path, stem: &str) -> Option<PathBuf> {
    let mut candidate = stem.to_owned();
    loop {
        let p = dir.join(format!("{candidate}_inputs.safetensors"));
        if p.is_file() {
            return Some(p);
        }
        let cut = candidate.rfind('_')?;
        candidate.truncate(cut);
    }
}

fn output_map(out: &ModelOutput) -> [(&'static str, &Tensor); 4] {
    [
        ("trajectory", &out.trajectory),
        ("probability", &out.probability),
        ("prediction", &out.prediction),
        ("output_trajectory", &out.output_trajectory),
    ]
}

/// Checks one weights file (`stem` names its outputs / intermediates files).
pub fn check_case(dir: &Path, stem: &str, weights: &Path) -> Result<CaseReport, PlannerError> {
    let inputs = inputs_for(dir, stem).ok_or_else(|| {
        file_err(
            weights,
            format!("no inputs file for `{stem}` in {}", dir.display()),
        )
    })?;
    let outputs_path = dir.join(format!("{stem}_outputs.safetensors"));
    if !outputs_path.is_file() {
        return Err(file_err(weights, format!("no {}", outputs_path.display())));
    }
    let mut vs = nn::VarStore::new(Device::Cpu);
    let model = PlanTf::new(vs.root(), &PlanTfConfig::paper())?;
    load_weights(&mut vs, weights)?;
    let batch = read_batch(&inputs)?;
    let (out, taps) = tch::no_grad(|| model.forward_with_intermediates(&batch, false))?;

    let golden = read_tensors(&outputs_path)?;
    let mut outputs = Vec::new();
    for (name, actual) in output_map(&out) {
        let expected = golden
            .get(name)
            .ok_or_else(|| file_err(&outputs_path, format!("missing output `{name}`")))?;
        outputs.push(compare(name, actual, expected));
    }

    let mut intermediates = Vec::new();
    let mut unmatched_intermediates = Vec::new();
    let inter_path = dir.join(format!("{stem}_intermediates.safetensors"));
    if inter_path.is_file() {
        let golden = read_tensors(&inter_path)?;
        let taps: HashMap<String, Tensor> = taps.into_iter().collect();
        let mut names: Vec<&String> = golden.keys().collect();
        names.sort();
        for name in names {
            match taps.get(name) {
                Some(actual) => intermediates.push(compare(name, actual, &golden[name])),
                None => unmatched_intermediates.push(name.clone()),
            }
        }
    }
    Ok(CaseReport {
        weights: weights.to_path_buf(),
        inputs,
        outputs,
        intermediates,
        unmatched_intermediates,
    })
}

/// Runs every weights file of `dir` (see the module docs). An error when the directory has
/// no weights file, or a weights file lacks its inputs / outputs.
pub fn check(dir: &Path) -> Result<ConformanceReport, PlannerError> {
    let files = weight_files(dir)?;
    if files.is_empty() {
        return Err(file_err(dir, "no *_weights.safetensors file".to_owned()));
    }
    let cases = files
        .iter()
        .map(|(stem, path)| check_case(dir, stem, path))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ConformanceReport {
        dir: dir.to_path_buf(),
        cases,
    })
}
