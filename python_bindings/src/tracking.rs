//! nuPlan's trackers and the motion models, callable one step at a time:
//! state + trajectory -> command (`Tracker.track`) -> next state (`MotionModel.propagate`).

use crate::errors::{catch_panic, runtime_error, value_error};
use crate::names::vehicle_model;
use crate::state::trajectory_from_any;
use crate::state::{command_from_any, command_to_dict, state_from_dict, state_to_dict};
use gapsim_env::dynamics::{MotionModel, VehicleModel};
use gapsim_env::tracker::{IlqrTracker, LqrTracker, Tracker};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// Tracker names of [`PyTracker`].
pub const STEP_TRACKER_NAMES: [&str; 2] = ["lqr", "ilqr"];

/// One of nuPlan's trackers (`lqr`, `ilqr`) with its default parameters.
#[pyclass(name = "Tracker", module = "gapsim._gapsim", frozen)]
pub struct PyTracker {
    kind: &'static str,
    inner: Mutex<Box<dyn Tracker>>,
}

#[pymethods]
impl PyTracker {
    #[new]
    #[pyo3(signature = (kind = "lqr"))]
    fn new(kind: &str) -> PyResult<Self> {
        let (kind, inner): (&'static str, Box<dyn Tracker>) = match kind {
            "lqr" => ("lqr", Box::new(LqrTracker::default())),
            "ilqr" => ("ilqr", Box::new(IlqrTracker::default())),
            other => {
                return Err(value_error(format!(
                    "unknown tracker '{other}': expected one of {} (perfect tracking has no \
                     command; use simulate(tracker='perfect'))",
                    STEP_TRACKER_NAMES.join(", ")
                )))
            }
        };
        Ok(Self {
            kind,
            inner: Mutex::new(inner),
        })
    }

    /// The tracker's name.
    #[getter]
    fn kind(&self) -> &'static str {
        self.kind
    }

    /// Clears the tracker's memory (nuPlan's trackers have none).
    fn reset(&self) -> PyResult<()> {
        self.inner.lock().map_err(runtime_error)?.reset();
        Ok(())
    }

    /// The command `{"accel", "steering_rate"}` to apply from `current_us` (the state's
    /// time by default) to `next_us` (0.1 s later by default) to follow `trajectory`.
    #[pyo3(signature = (state, trajectory, current_us = None, next_us = None))]
    fn track<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        trajectory: &Bound<'py, PyAny>,
        current_us: Option<i64>,
        next_us: Option<i64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let state = state_from_dict(state)?;
        let trajectory = trajectory_from_any(trajectory)?;
        let now = current_us.unwrap_or(state.time_us);
        let next = next_us.unwrap_or(now + 100_000);
        if next <= now {
            return Err(value_error(format!(
                "next_us ({next}) must be after current_us ({now})"
            )));
        }
        let command = py.detach(|| {
            catch_panic("Tracker.track", || {
                let mut t = self.inner.lock().map_err(runtime_error)?;
                t.track(now, next, &state, &trajectory).map_err(value_error)
            })
        })?;
        command_to_dict(py, command)
    }

    fn __repr__(&self) -> String {
        format!("Tracker({:?})", self.kind)
    }
}

/// A vehicle motion model (`kinematic`: nuPlan's bicycle; `dynamic`: single track with
/// linear tires), Pacifica parameters.
#[pyclass(name = "MotionModel", module = "gapsim._gapsim", frozen)]
pub struct PyMotionModel {
    model: VehicleModel,
}

#[pymethods]
impl PyMotionModel {
    #[new]
    #[pyo3(signature = (name = "kinematic"))]
    fn new(name: &str) -> PyResult<Self> {
        Ok(Self {
            model: vehicle_model(name)?,
        })
    }

    /// The model's name.
    #[getter]
    fn name(&self) -> &'static str {
        self.model.name()
    }

    /// The state `dt_us` microseconds after `state` under `command`.
    #[pyo3(signature = (state, command, dt_us = 100_000))]
    fn propagate<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        command: &Bound<'py, PyAny>,
        dt_us: i64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if dt_us <= 0 {
            return Err(value_error(format!("dt_us must be positive, got {dt_us}")));
        }
        let state = state_from_dict(state)?;
        let command = command_from_any(command)?;
        let next = catch_panic("MotionModel.propagate", || {
            Ok(self.model.propagate(&state, command, dt_us))
        })?;
        state_to_dict(py, &next)
    }

    fn __repr__(&self) -> String {
        format!("MotionModel({:?})", self.model.name())
    }
}
