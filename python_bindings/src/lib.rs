//! gapsim's Python extension (`gapsim._gapsim`): the vectorized tracking environment with
//! zero-copy numpy buffers, suites, the batched simulator with nuPlan's scores, and the
//! trackers and motion models one step at a time. The `gapsim` Python package wraps it
//! into gymnasium environments (`python_bindings/python/gapsim`).

mod errors;
mod names;
mod render;
mod simulate;
mod state;
mod suite;
mod tracking;
mod vec_env;

use pyo3::prelude::*;

/// The extension module.
#[pymodule]
fn _gapsim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<suite::PySuite>()?;
    m.add_class::<vec_env::PyVecEnv>()?;
    m.add_class::<tracking::PyTracker>()?;
    m.add_class::<tracking::PyMotionModel>()?;
    m.add_function(wrap_pyfunction!(suite::load_suite, m)?)?;
    m.add_function(wrap_pyfunction!(suite::generate_suite, m)?)?;
    m.add_function(wrap_pyfunction!(suite::generate_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(suite::import_scenarionet, m)?)?;
    m.add_function(wrap_pyfunction!(suite::scenario_type_names, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    m.add("STATE_FIELDS", state::STATE_FIELDS.to_vec())?;
    m.add("PLANNER_NAMES", names::PLANNER_NAMES.to_vec())?;
    m.add("TRACKER_NAMES", names::TRACKER_NAMES.to_vec())?;
    m.add("AGENT_NAMES", names::AGENT_NAMES.to_vec())?;
    m.add("MODE_NAMES", names::MODE_NAMES.to_vec())?;
    m.add(
        "VEHICLE_MODEL_NAMES",
        gapsim_env::dynamics::VehicleModel::NAMES.to_vec(),
    )?;
    m.add(
        "REWARD_TERM_NAMES",
        gapsim_env::rl::REWARD_TERM_NAMES.to_vec(),
    )?;
    m.add("OBSERVATION_VERSION", gapsim_env::rl::OBSERVATION_VERSION)?;
    Ok(())
}
