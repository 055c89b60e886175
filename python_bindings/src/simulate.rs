//! `simulate`: a suite x planner x tracker x vehicle model run, scored with nuPlan's CLS
//! (closed loop) or OLS (open loop), one dict per scenario.

use crate::errors::{catch_panic, value_error};
use crate::names::{controller_kind, sim_mode, vehicle_model, PlannerSpec};
use crate::suite::PySuite;
use gapsim_env::dynamics::ActuatorConfig;
use gapsim_env::metrics::{closed_loop_score, score_run};
use gapsim_env::replay::{Replay, ReplayLabels};
use gapsim_env::sim::{run_batch, SimMode};
use gapsim_env::tracker::Controller;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A scenario's metrics (name, score), its score and, when asked for, its replay (JSON).
type Scored = (Vec<(&'static str, f64)>, f64, Option<String>);

/// Simulates every scenario of `suite` in parallel and returns one dict per scenario, in
/// suite order: `scenario`, `scenario_type`, `planner`, `tracker`, `vehicle_model`,
/// `agents`, `mode`, `score` (None when it failed), `error` (None when it ran), and each
/// metric by name (nuPlan's CLS metrics, or ADE/FDE/AHE/FHE/miss in open loop); with
/// `replays` (closed loop only), `replay`: the run as a `gapsim-replay/1` JSON string.
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python keyword arguments, as `gapsim simulate` takes them
#[pyo3(signature = (suite, planner = "log-replay", tracker = "lqr", vehicle_model = "kinematic", agents = "log", mode = "closed", replays = false))]
pub fn simulate<'py>(
    py: Python<'py>,
    suite: &PySuite,
    planner: &str,
    tracker: &str,
    vehicle_model: &str,
    agents: &str,
    mode: &str,
    replays: bool,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let spec = PlannerSpec::parse(planner)?;
    let kind = controller_kind(tracker)?;
    let model = self::vehicle_model(vehicle_model)?;
    let sim = sim_mode(agents, mode)?;
    if replays && sim == SimMode::OpenLoop {
        return Err(value_error(
            "replays=True needs a closed-loop run (mode=\"closed\")",
        ));
    }
    let labels = ReplayLabels {
        planner: planner.to_owned(),
        tracker: tracker.to_owned(),
        vehicle_model: vehicle_model.to_owned(),
        agents: agents.to_owned(),
    };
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
                &|s, h| -> Scored {
                    if !replays {
                        let (metrics, score) = score_run(sim, s, h);
                        return (metrics, score, None);
                    }
                    let c = closed_loop_score(s, h);
                    let replay = Replay::new(s, h, &c, labels.clone());
                    let metrics = c.metrics().iter().map(|m| (m.name, m.score)).collect();
                    let json = serde_json::to_string(&replay)
                        .expect("a replay is strings, numbers and lists");
                    (metrics, c.score, Some(json))
                },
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
                Ok((metrics, score, replay)) => {
                    d.set_item("score", score)?;
                    d.set_item("error", py.None())?;
                    for (name, v) in metrics {
                        d.set_item(name, v)?;
                    }
                    if let Some(json) = replay {
                        d.set_item("replay", json)?;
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
