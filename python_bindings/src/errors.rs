//! Rust errors as Python exceptions: bad arguments become `ValueError`, failures of a run
//! `RuntimeError`, and a panic (a bug) a `RuntimeError` instead of unwinding into Python.

use gapsim_env::rl::RlError;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::{PyErr, PyResult};
use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A `ValueError` with `e`'s message.
pub fn value_error(e: impl Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A `RuntimeError` with `e`'s message.
pub fn runtime_error(e: impl Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// The environment's errors: bad arguments (action shape, non-finite action, config) are
/// `ValueError`, the others (`step` before `reset`, planner or reset failures)
/// `RuntimeError`; the message is the Rust one.
pub fn rl_error(e: RlError) -> PyErr {
    match e {
        RlError::ActionShape { .. } | RlError::NonFiniteAction { .. } | RlError::Config { .. } => {
            value_error(e)
        }
        RlError::NotReset | RlError::Planner { .. } | RlError::Reset { .. } => runtime_error(e),
    }
}

/// Runs `f`, turning a panic into a `RuntimeError` naming `what` (no Python lock is needed:
/// the error is built lazily).
pub fn catch_panic<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_owned());
        Err(runtime_error(format!(
            "{what}: internal error (please report): {message}"
        )))
    })
}
