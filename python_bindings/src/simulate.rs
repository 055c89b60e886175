//! `simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's CLS
//! (closed loop) or OLS (open loop), one dict per scenario.

use crate::errors::{catch_panic, value_error};
use crate::names::{controller_kind, sim_mode, vehicle_model, PlannerSpec};
use crate::suite::PySuite;
use gapsim_env::dynamics::ActuatorConfig;
use gapsim_env::metrics::score_run;
use gapsim_env::sim::run_batch;
use gapsim_env::tracker::Controller;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A scenario's metrics (name, score) and its score.
type Scored = (Vec<(&'static str, f64)>, f64);

/// Simulates every scenario of `suite` in parallel and returns one dict per scenario, in
/// suite order: `scenario`, `scenario_type`, `planner`, `tracker`, `vehicle_model`,
/// `agents`, `mode`, `score` (None when it failed), `error` (None when it ran), and each
/// metric by name (nuPlan's CLS metrics, or ADE/FDE/AHE/FHE/miss in open loop).
#[pyfunction]
#[pyo3(signature = (suite, planner = "log-replay", tracker = "lqr", vehicle_model = "kinematic", agents = "log", mode = "closed"))]
pub fn simulate<'py>(
    py: Python<'py>,
    suite: &PySuite,
    planner: &str,
    tracker: &str,
    vehicle_model: &str,
    agents: &str,
    mode: &str,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let spec = PlannerSpec::parse(planner)?;
    let kind = controller_kind(tracker)?;
    let model = self::vehicle_model(vehicle_model)?;
    let sim = sim_mode(agents, mode)?;
    // surface a controller that cannot be built before the batch starts
    drop(
        kind.build(model.clone(), ActuatorConfig::default())
            .map_err(value_error)?,
    );
    let scenarios = suite.scenarios.clone();
    let results = py.detach(|| {
        catch_panic("simulate", || {
            let make_controller = || -> Box<dyn Controller> {
                kind.build(model.clone(), ActuatorConfig::default())
                    .expect("the controller was built once above")
            };
            Ok(run_batch(
                &scenarios,
                sim,
                &|| spec.make(),
                &make_controller,
                &|s, h| -> Scored { score_run(sim, s, h) },
                &|_, _| {},
            ))
        })
    })?;
    scenarios
        .iter()
        .zip(results)
        .map(|(s, r)| {
            let d = PyDict::new(py);
            d.set_item("scenario", &s.name)?;
            d.set_item(
                "scenario_type",
                s.scenario_type.map_or("untagged", |t| t.name()),
            )?;
            d.set_item("planner", planner)?;
            d.set_item("tracker", tracker)?;
            d.set_item("vehicle_model", vehicle_model)?;
            d.set_item("agents", agents)?;
            d.set_item("mode", mode)?;
            match r {
                Ok((metrics, score)) => {
                    d.set_item("score", score)?;
                    d.set_item("error", py.None())?;
                    for (name, v) in metrics {
                        d.set_item(name, v)?;
                    }
                }
                Err(e) => {
                    d.set_item("score", py.None())?;
                    d.set_item("error", e.to_string())?;
                }
            }
            Ok(d)
        })
        .collect()
}
