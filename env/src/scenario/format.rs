//! Scenario files: JSON for one scenario (readable, diffable), and a compact binary format
//! for suites (a magic header, a version, then postcard-encoded data). Files are written
//! atomically (temporary file + rename).

use super::{Scenario, SCENARIO_FORMAT};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Magic bytes at the start of a binary suite file.
const SUITE_MAGIC: &[u8; 8] = b"GAPSUITE";
/// Version of the binary suite layout.
pub const SUITE_VERSION: u32 = 1;

/// Why a scenario or suite file could not be read or written.
#[derive(Debug, Error)]
pub enum FormatError {
    /// I/O failure.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Malformed content.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// A named collection of scenarios, as generated or imported together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Suite {
    /// Suite name (e.g. `synth-test14-random`).
    pub name: String,
    /// Seed the suite was generated from.
    pub seed: u64,
    /// Version of the generator that produced it.
    pub generator_version: String,
    /// The scenarios.
    pub scenarios: Vec<Scenario>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FormatError + '_ {
    move |source| FormatError::Io {
        path: path.to_owned(),
        source,
    }
}

fn invalid(path: &Path, message: impl Into<String>) -> FormatError {
    FormatError::Invalid {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// Writes `bytes` to `path` atomically ([`crate::atomic_file::write`]), naming the path in
/// the error.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    crate::atomic_file::write(path, bytes).map_err(io(path))
}

/// Writes one scenario as JSON.
pub fn save_scenario_json(path: &Path, scenario: &Scenario) -> Result<(), FormatError> {
    let text = serde_json::to_string(scenario).map_err(|e| invalid(path, e.to_string()))?;
    write_atomic_bytes(path, text.as_bytes())
}

/// Reads one scenario from JSON, validating it.
pub fn load_scenario(path: &Path) -> Result<Scenario, FormatError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let s: Scenario = serde_json::from_str(&text).map_err(|e| invalid(path, e.to_string()))?;
    if s.format != SCENARIO_FORMAT {
        return Err(invalid(
            path,
            format!(
                "format: expected \"{SCENARIO_FORMAT}\", found \"{}\"",
                s.format
            ),
        ));
    }
    s.validate().map_err(|m| invalid(path, m))?;
    Ok(s)
}

/// Writes a suite in the binary format.
pub fn save_suite(path: &Path, suite: &Suite) -> Result<(), FormatError> {
    let mut bytes = Vec::with_capacity(1 << 20);
    bytes.extend_from_slice(SUITE_MAGIC);
    bytes.extend_from_slice(&SUITE_VERSION.to_le_bytes());
    let body = postcard::to_stdvec(suite).map_err(|e| invalid(path, e.to_string()))?;
    bytes.extend_from_slice(&body);
    write_atomic_bytes(path, &bytes)
}

/// Reads a binary suite, checking the header and validating each scenario.
pub fn load_suite(path: &Path) -> Result<Suite, FormatError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    if bytes.len() < 12 || &bytes[..8] != SUITE_MAGIC {
        return Err(invalid(path, "not a gapsim suite file (bad magic bytes)"));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != SUITE_VERSION {
        return Err(invalid(
            path,
            format!("suite format version {version}, this gapsim reads version {SUITE_VERSION}"),
        ));
    }
    let suite: Suite = postcard::from_bytes(&bytes[12..])
        .map_err(|e| invalid(path, format!("corrupt suite: {e}")))?;
    for (i, s) in suite.scenarios.iter().enumerate() {
        s.validate()
            .map_err(|m| invalid(path, format!("scenario {i} ({}): {m}", s.name)))?;
    }
    Ok(suite)
}
