//! Importer of ScenarioNet datasets (MetaDrive's `ScenarioDescription`, one pickle per
//! scenario): nuScenes, nuPlan, Waymo Open Motion, Argoverse 2, Lyft, as ScenarioNet
//! converts them (format notes: `shared/spec/scenarionet.md`, the importer:
//! `docs/scenarionet.md`).
//!
//! Files are read by [`pickle`], a safe reader that runs no code. A scenario file becomes a
//! gapsim [`Scenario`] at 10 Hz ([`import_file`]): the SDC is the ego, every other track an
//! agent, the lanes with their connectivity grouped into roadblocks, lights per controlled
//! lane, the route along the ego's logged lanes. What the importer leaves out is counted
//! in [`Imported::dropped`], never dropped silently. A dataset folder lists its scenario
//! files through `dataset_summary.pkl` / `dataset_mapping.pkl` ([`scenario_files`]).

mod build;
mod map;
pub mod pickle;
mod value;

pub use build::import_file;

use super::Scenario;
use pickle::{PickleError, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Version of this importer, recorded in the scenario metadata.
pub const IMPORTER_VERSION: &str = "scenarionet-import/1";

/// Largest scenario or summary file read [bytes].
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Why a ScenarioNet file or folder could not be imported.
#[derive(Debug, Error)]
pub enum ImportError {
    /// A file or folder could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pickle was refused by the safe reader.
    #[error("{path}: {source}")]
    Pickle {
        /// The file.
        path: PathBuf,
        /// What the reader refused.
        source: PickleError,
    },
    /// A field is missing, has the wrong type or shape, or a value is out of range.
    #[error("{path}: `{field}`: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// Key path in the scenario, dotted (`tracks.ego.state.position`).
        field: String,
        /// What was expected.
        problem: String,
    },
    /// A folder holds no scenario file.
    #[error("{path}: no ScenarioNet scenario files (sd_*.pkl or digit-named .pkl, or a dataset_summary.pkl)")]
    Empty {
        /// The folder.
        path: PathBuf,
    },
}

/// A scenario imported from one file, with what was left out.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The scenario.
    pub scenario: Scenario,
    /// What the importer did not keep, by reason, with counts.
    pub dropped: BTreeMap<String, usize>,
}

/// Totals over imported files.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportSummary {
    /// Scenarios imported.
    pub scenarios: usize,
    /// Agents imported.
    pub agents: usize,
    /// Lanes and connectors imported.
    pub lanes: usize,
    /// Traffic lights imported.
    pub traffic_lights: usize,
    /// What was left out, by reason, summed over the files.
    pub dropped: BTreeMap<String, usize>,
}

impl ImportSummary {
    /// Adds one imported scenario.
    pub fn add(&mut self, i: &Imported) {
        self.scenarios += 1;
        self.agents += i.scenario.agents.len();
        self.lanes += i.scenario.map.lanes.len();
        self.traffic_lights += i.scenario.map.traffic_lights.len();
        for (k, n) in &i.dropped {
            *self.dropped.entry(k.clone()).or_default() += n;
        }
    }
}

/// Reads and parses a pickle with the safe reader.
pub(crate) fn read_pickle(path: &Path) -> Result<Value, ImportError> {
    let io = |source| ImportError::Io {
        path: path.to_owned(),
        source,
    };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_FILE_BYTES {
        return Err(ImportError::Field {
            path: path.to_owned(),
            field: String::new(),
            problem: format!("file of {len} bytes exceeds the {MAX_FILE_BYTES}-byte limit"),
        });
    }
    let bytes = std::fs::read(path).map_err(io)?;
    pickle::parse(&bytes).map_err(|source| ImportError::Pickle {
        path: path.to_owned(),
        source,
    })
}

/// True for a ScenarioNet scenario file name: `.pkl` with a stem that starts with `sd_` or
/// is all digits (legacy).
pub fn is_scenario_file_name(name: &str) -> bool {
    name.strip_suffix(".pkl").is_some_and(|stem| {
        stem.starts_with("sd_") || (!stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// The scenario files of `path`: the file itself, or a dataset folder's files as MetaDrive
/// resolves them (`dataset_summary.pkl` names them, `dataset_mapping.pkl` gives each its
/// sub-folder; without a summary, the folder's scenario files in name order).
pub fn scenario_files(path: &Path) -> Result<Vec<PathBuf>, ImportError> {
    if !path.is_dir() {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        if matches!(
            name.as_deref(),
            Some("dataset_summary.pkl" | "dataset_mapping.pkl")
        ) {
            return scenario_files(path.parent().unwrap_or(Path::new(".")));
        }
        if !path.exists() {
            return Err(ImportError::Io {
                path: path.to_owned(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        return Ok(vec![path.to_owned()]);
    }
    let summary = path.join("dataset_summary.pkl");
    let files = if summary.is_file() {
        let names = value::dict_keys(&read_pickle(&summary)?, &summary, "")?;
        let mapping_path = path.join("dataset_mapping.pkl");
        let mapping: BTreeMap<String, String> = if mapping_path.is_file() {
            value::string_map(&read_pickle(&mapping_path)?, &mapping_path)?
        } else {
            BTreeMap::new()
        };
        let mut files = Vec::with_capacity(names.len());
        for name in names {
            let dir = mapping.get(&name).map(String::as_str).unwrap_or("");
            let f = path.join(dir).join(&name);
            if !f.is_file() {
                return Err(ImportError::Field {
                    path: summary.clone(),
                    field: name.clone(),
                    problem: format!("listed scenario file {} does not exist", f.display()),
                });
            }
            files.push(f);
        }
        files
    } else {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|source| ImportError::Io {
                path: path.to_owned(),
                source,
            })?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| {
                p.is_file()
                    && p.file_name()
                        .is_some_and(|n| is_scenario_file_name(&n.to_string_lossy()))
            })
            .collect();
        files.sort();
        files
    };
    if files.is_empty() {
        return Err(ImportError::Empty {
            path: path.to_owned(),
        });
    }
    Ok(files)
}
