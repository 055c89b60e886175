//! Paths the planner's integration tests share.

// every test binary compiles this module and none uses all of it
#![allow(dead_code)]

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

/// The original PlanTF network's fixtures: `$GAPSIM_SHARED/plantf_conformance`, or
/// `shared/` beside the checkout. Panics (the test fails) when the folder is absent: a
/// golden test must never pass without its data.
pub fn plantf_fixtures() -> PathBuf {
    let dir = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared"))
        .join("plantf_conformance");
    assert!(
        dir.is_dir(),
        "{} not found: the PlanTF conformance fixtures live in shared/ beside the checkout (or set GAPSIM_SHARED)",
        dir.display()
    );
    dir
}
