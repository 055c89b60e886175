//! Paths the planner's integration tests share.

use std::path::{Path, PathBuf};

/// The repository's root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The project's Python (the venv `make` creates), or `GAPSIM_PYTHON`.
pub fn python() -> PathBuf {
    std::env::var_os("GAPSIM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"))
}
