//! Tracker conformance cases: the `gapsim-tracker-case/1` input format, the
//! `gapsim-tracker-result/1` output format, running a case through a controller, and
//! comparing a result with nuPlan's expected output (see `spec/conformance.md`).
//!
//! The loop reproduces nuPlan's `Simulation` with a log-replay planner: at iteration k the
//! planner returns the reference state at t_k followed by every reference state with
//! t_k < t <= t_k + horizon; the controller receives the simulated ego state.

use crate::dynamics::{ActuatorConfig, VehicleModel};
use crate::geometry::wrap_angle;
use crate::state::{s_to_us, us_to_s, EgoState};
use crate::tracker::{ControllerKind, TrackError};
use crate::trajectory::Trajectory;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Format tag of a case file.
pub const CASE_FORMAT: &str = "gapsim-tracker-case/1";
/// Format tag of a result file.
pub const RESULT_FORMAT: &str = "gapsim-tracker-result/1";
/// Tolerance on position, every step [m].
pub const POSITION_TOLERANCE: f64 = 1e-4;
/// Tolerance on heading, every step [rad].
pub const HEADING_TOLERANCE: f64 = 1e-5;

/// Why a case or result file could not be used.
#[derive(Debug, Error)]
pub enum CaseError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid JSON of the expected shape.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message (names the missing or mistyped field, with line and column).
        message: String,
    },
    /// A field has an invalid value.
    #[error("{path}: field `{field}`: {problem}")]
    Field {
        /// The file.
        path: PathBuf,
        /// Dotted path of the field, with an index where it applies.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// The controller failed during the run.
    #[error("{path}: iteration {iteration} (t = {time_s} s): {source}")]
    Run {
        /// The case file.
        path: PathBuf,
        /// The iteration.
        iteration: usize,
        /// Its time [s].
        time_s: f64,
        /// The tracker's error.
        source: TrackError,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    format: String,
    name: String,
    dt: Option<f64>,
    steps: usize,
    horizon_s: Option<f64>,
    initial_state: RawInitial,
    reference: RawReference,
}

#[derive(Deserialize)]
struct RawInitial {
    t: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
    heading: Option<f64>,
    vx: Option<f64>,
    vy: Option<f64>,
    ax: Option<f64>,
    ay: Option<f64>,
    steering_angle: Option<f64>,
    steering_rate: Option<f64>,
    yaw_rate: Option<f64>,
    yaw_accel: Option<f64>,
}

#[derive(Deserialize)]
struct RawReference {
    t: Vec<Option<f64>>,
    x: Vec<Option<f64>>,
    y: Vec<Option<f64>>,
    heading: Vec<Option<f64>>,
    vx: Vec<Option<f64>>,
    vy: Vec<Option<f64>>,
    ax: Vec<Option<f64>>,
    ay: Vec<Option<f64>>,
    steering_angle: Vec<Option<f64>>,
}

/// A validated tracker conformance case.
#[derive(Debug, Clone)]
pub struct TrackingCase {
    /// Case name.
    pub name: String,
    /// Simulation step [us].
    pub dt_us: i64,
    /// Number of controller propagations.
    pub steps: usize,
    /// Planner horizon [us].
    pub horizon_us: i64,
    /// The ego state at iteration 0.
    pub initial_state: EgoState,
    /// The reference (logged) states, rear axle, increasing in time.
    pub reference: Vec<EgoState>,
}

/// Replaces the non-JSON tokens `NaN`, `Infinity`, `-Infinity` (written by Python's json)
/// outside strings with `null`, so that they are reported as non-finite values of a named
/// field rather than as a syntax error.
fn nonfinite_to_null(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            out.push(c);
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            rest = &rest[c.len_utf8()..];
            continue;
        }
        if c == '"' {
            in_string = true;
        } else {
            let token = ["-Infinity", "Infinity", "NaN"]
                .into_iter()
                .find(|t| rest.starts_with(t));
            if let Some(t) = token {
                out.push_str("null");
                rest = &rest[t.len()..];
                continue;
            }
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CaseError> {
    let text = std::fs::read_to_string(path).map_err(|source| CaseError::Io {
        path: path.to_owned(),
        source,
    })?;
    serde_json::from_str(&nonfinite_to_null(&text)).map_err(|e| CaseError::Json {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

struct Fields<'a> {
    path: &'a Path,
}

impl Fields<'_> {
    fn err(&self, field: impl Into<String>, problem: impl Into<String>) -> CaseError {
        CaseError::Field {
            path: self.path.to_owned(),
            field: field.into(),
            problem: problem.into(),
        }
    }

    fn finite(&self, field: &str, v: Option<f64>) -> Result<f64, CaseError> {
        match v {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(self.err(
                field,
                "must be a finite number (found NaN, Infinity or null)",
            )),
        }
    }

    fn series(&self, field: &str, v: &[Option<f64>], n: usize) -> Result<Vec<f64>, CaseError> {
        if v.len() != n {
            return Err(self.err(
                field,
                format!("has {} entries, but reference.t has {n}", v.len()),
            ));
        }
        v.iter()
            .enumerate()
            .map(|(i, x)| self.finite(&format!("{field}[{i}]"), *x))
            .collect()
    }
}

impl TrackingCase {
    /// Reads and validates a case file.
    pub fn load(path: &Path) -> Result<Self, CaseError> {
        let raw: RawCase = read_json(path)?;
        let f = Fields { path };
        if raw.format != CASE_FORMAT {
            return Err(f.err(
                "format",
                format!("expected \"{CASE_FORMAT}\", found \"{}\"", raw.format),
            ));
        }
        let dt = f.finite("dt", raw.dt)?;
        if dt <= 0.0 || s_to_us(dt) <= 0 {
            return Err(f.err("dt", format!("must be positive, got {dt}")));
        }
        let horizon = f.finite("horizon_s", raw.horizon_s)?;
        if horizon <= 0.0 {
            return Err(f.err("horizon_s", format!("must be positive, got {horizon}")));
        }
        let i = &raw.initial_state;
        let initial_state = EgoState {
            time_us: s_to_us(f.finite("initial_state.t", i.t)?),
            x: f.finite("initial_state.x", i.x)?,
            y: f.finite("initial_state.y", i.y)?,
            heading: f.finite("initial_state.heading", i.heading)?,
            vx: f.finite("initial_state.vx", i.vx)?,
            vy: f.finite("initial_state.vy", i.vy)?,
            ax: f.finite("initial_state.ax", i.ax)?,
            ay: f.finite("initial_state.ay", i.ay)?,
            steering_angle: f.finite("initial_state.steering_angle", i.steering_angle)?,
            steering_rate: f.finite("initial_state.steering_rate", i.steering_rate)?,
            yaw_rate: f.finite("initial_state.yaw_rate", i.yaw_rate)?,
            yaw_accel: f.finite("initial_state.yaw_accel", i.yaw_accel)?,
        };
        let r = &raw.reference;
        let n = r.t.len();
        if n < 2 {
            return Err(f.err("reference.t", format!("needs at least 2 samples, has {n}")));
        }
        let t = f.series("reference.t", &r.t, n)?;
        let x = f.series("reference.x", &r.x, n)?;
        let y = f.series("reference.y", &r.y, n)?;
        let heading = f.series("reference.heading", &r.heading, n)?;
        let vx = f.series("reference.vx", &r.vx, n)?;
        let vy = f.series("reference.vy", &r.vy, n)?;
        let ax = f.series("reference.ax", &r.ax, n)?;
        let ay = f.series("reference.ay", &r.ay, n)?;
        let steer = f.series("reference.steering_angle", &r.steering_angle, n)?;
        let mut reference = Vec::with_capacity(n);
        for k in 0..n {
            let time_us = s_to_us(t[k]);
            if k > 0 && time_us <= reference.last().map_or(i64::MIN, |s: &EgoState| s.time_us) {
                return Err(f.err(
                    format!("reference.t[{k}]"),
                    format!(
                        "timestamps must strictly increase: {} s follows {} s",
                        t[k],
                        t[k - 1]
                    ),
                ));
            }
            reference.push(EgoState {
                time_us,
                x: x[k],
                y: y[k],
                heading: heading[k],
                vx: vx[k],
                vy: vy[k],
                ax: ax[k],
                ay: ay[k],
                steering_angle: steer[k],
                ..Default::default()
            });
        }
        let case = Self {
            name: raw.name,
            dt_us: s_to_us(dt),
            steps: raw.steps,
            horizon_us: s_to_us(horizon),
            initial_state,
            reference,
        };
        let first = case.reference[0].time_us;
        let last = case.reference[n - 1].time_us;
        if first > initial_state.time_us {
            return Err(f.err(
                "reference.t[0]",
                format!(
                    "the reference starts at {} s, after the initial state's t = {} s: it must cover the current time",
                    us_to_s(first),
                    us_to_s(initial_state.time_us)
                ),
            ));
        }
        let needed = case.iteration_us(case.steps);
        if needed > last {
            return Err(f.err(
                "steps",
                format!(
                    "{} steps of {dt} s need the reference to reach t = {} s, but it ends at {} s",
                    case.steps,
                    us_to_s(needed),
                    us_to_s(last)
                ),
            ));
        }
        Ok(case)
    }

    /// Time of iteration `k` [us].
    pub fn iteration_us(&self, k: usize) -> i64 {
        self.initial_state.time_us + k as i64 * self.dt_us
    }

    /// Runs the case through a controller of `kind` over `model` (and `actuator`).
    /// Returns the `steps + 1` ego states, the initial one first.
    pub fn run(
        &self,
        path: &Path,
        kind: ControllerKind,
        model: VehicleModel,
        actuator: ActuatorConfig,
    ) -> Result<Vec<EgoState>, CaseError> {
        let run_err = |iteration: usize, source: TrackError| CaseError::Run {
            path: path.to_owned(),
            iteration,
            time_s: us_to_s(self.iteration_us(iteration)),
            source,
        };
        let mut controller = kind.build(model, actuator).map_err(|e| run_err(0, e))?;
        controller.reset(&self.initial_state);
        let mut states = Vec::with_capacity(self.steps + 1);
        states.push(self.initial_state);
        let mut trajectory = Trajectory::default();
        let mut state = self.initial_state;
        for k in 0..self.steps {
            let (now, next) = (self.iteration_us(k), self.iteration_us(k + 1));
            let lo = self.reference.partition_point(|s| s.time_us < now);
            let hi = self
                .reference
                .partition_point(|s| s.time_us <= now + self.horizon_us);
            trajectory
                .assign(&self.reference[lo..hi])
                .map_err(|e| run_err(k, e.into()))?;
            state = controller
                .step(now, next, &state, &trajectory)
                .map_err(|e| run_err(k, e))?;
            states.push(state);
        }
        Ok(states)
    }
}

/// A tracker result in the `gapsim-tracker-result/1` format.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrackingResult {
    /// `gapsim-tracker-result/1`.
    pub format: String,
    /// Case name.
    pub case: String,
    /// Controller name.
    pub controller: String,
    /// The states, one entry per step plus the initial state.
    pub states: ResultStates,
}

/// State series of a [`TrackingResult`].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ResultStates {
    /// Time [s] (`time_us * 1e-6`).
    pub t: Vec<f64>,
    /// Rear-axle x [m].
    pub x: Vec<f64>,
    /// Rear-axle y [m].
    pub y: Vec<f64>,
    /// Heading [rad].
    pub heading: Vec<f64>,
    /// Longitudinal velocity [m/s].
    pub vx: Vec<f64>,
    /// Longitudinal acceleration [m/s^2].
    pub ax: Vec<f64>,
    /// Steering angle [rad].
    pub steering_angle: Vec<f64>,
    /// Steering rate [rad/s].
    pub steering_rate: Vec<f64>,
    /// Yaw rate [rad/s].
    pub yaw_rate: Vec<f64>,
}

impl TrackingResult {
    /// A result from simulated states.
    pub fn from_states(case: &str, controller: &str, states: &[EgoState]) -> Self {
        let mut s = ResultStates::default();
        for e in states {
            s.t.push(e.time_s());
            s.x.push(e.x);
            s.y.push(e.y);
            s.heading.push(e.heading);
            s.vx.push(e.vx);
            s.ax.push(e.ax);
            s.steering_angle.push(e.steering_angle);
            s.steering_rate.push(e.steering_rate);
            s.yaw_rate.push(e.yaw_rate);
        }
        Self {
            format: RESULT_FORMAT.to_owned(),
            case: case.to_owned(),
            controller: controller.to_owned(),
            states: s,
        }
    }

    /// Reads an expected-result file, checking its format and series lengths.
    pub fn load(path: &Path) -> Result<Self, CaseError> {
        let r: Self = read_json(path)?;
        let f = Fields { path };
        if r.format != RESULT_FORMAT {
            return Err(f.err(
                "format",
                format!("expected \"{RESULT_FORMAT}\", found \"{}\"", r.format),
            ));
        }
        let n = r.states.t.len();
        for (name, v) in [
            ("states.x", &r.states.x),
            ("states.y", &r.states.y),
            ("states.heading", &r.states.heading),
        ] {
            if v.len() != n {
                return Err(f.err(name, format!("has {} entries, states.t has {n}", v.len())));
            }
        }
        Ok(r)
    }
}

/// Largest deviations of a result from an expected one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    /// Largest position error over all steps [m].
    pub max_position: f64,
    /// Largest heading error over all steps [rad].
    pub max_heading: f64,
    /// Step of the largest position error.
    pub worst_step: usize,
}

impl Deviation {
    /// True when within [`POSITION_TOLERANCE`] and [`HEADING_TOLERANCE`].
    pub fn passes(&self) -> bool {
        self.max_position <= POSITION_TOLERANCE && self.max_heading <= HEADING_TOLERANCE
    }
}

/// Compares simulated states with an expected result, step by step (matched by index).
/// Errors if the lengths differ.
pub fn compare(states: &[EgoState], expected: &TrackingResult) -> Result<Deviation, String> {
    let e = &expected.states;
    if e.t.len() != states.len() {
        return Err(format!(
            "expected {} states, simulated {}",
            e.t.len(),
            states.len()
        ));
    }
    let mut d = Deviation {
        max_position: 0.0,
        max_heading: 0.0,
        worst_step: 0,
    };
    for (k, s) in states.iter().enumerate() {
        let pos = (s.x - e.x[k]).hypot(s.y - e.y[k]);
        let head = wrap_angle(s.heading - e.heading[k]).abs();
        // NaN never passes
        if pos.is_nan() || pos > d.max_position {
            d.max_position = if pos.is_nan() { f64::INFINITY } else { pos };
            d.worst_step = k;
        }
        if head.is_nan() || head > d.max_heading {
            d.max_heading = if head.is_nan() { f64::INFINITY } else { head };
        }
    }
    Ok(d)
}

/// Outcome of one (case, controller) pair of a conformance directory.
#[derive(Debug)]
pub struct CaseReport {
    /// Case name (file stem).
    pub case: String,
    /// Controller.
    pub controller: ControllerKind,
    /// The deviation, or why the pair could not be checked.
    pub outcome: Result<Deviation, String>,
}

impl CaseReport {
    /// True when the pair ran and is within tolerance.
    pub fn passes(&self) -> bool {
        matches!(&self.outcome, Ok(d) if d.passes())
    }
}

/// Runs every case of `dir` (`NAME.json`) against each `NAME.CONTROLLER.expected.json` beside
/// it, with nuPlan's kinematic bicycle. A case without any expected file is reported as an
/// error for each controller.
pub fn run_directory(dir: &Path) -> Result<Vec<CaseReport>, CaseError> {
    let entries = std::fs::read_dir(dir).map_err(|source| CaseError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut cases: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p.to_string_lossy().ends_with(".expected.json")
        })
        .collect();
    cases.sort();
    let mut reports = Vec::new();
    for path in cases {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let case = TrackingCase::load(&path);
        let mut any_expected = false;
        for kind in ControllerKind::ALL {
            let expected_path = dir.join(format!("{stem}.{}.expected.json", kind.name()));
            if !expected_path.exists() {
                continue;
            }
            any_expected = true;
            let outcome = match &case {
                Err(e) => Err(e.to_string()),
                Ok(case) => TrackingResult::load(&expected_path)
                    .map_err(|e| e.to_string())
                    .and_then(|expected| {
                        case.run(
                            &path,
                            kind,
                            VehicleModel::default(),
                            ActuatorConfig::default(),
                        )
                        .map_err(|e| e.to_string())
                        .and_then(|states| compare(&states, &expected))
                    }),
            };
            reports.push(CaseReport {
                case: stem.clone(),
                controller: kind,
                outcome,
            });
        }
        if !any_expected {
            reports.push(CaseReport {
                case: stem.clone(),
                controller: ControllerKind::Lqr,
                outcome: Err(format!(
                    "no expected file {stem}.{{lqr,ilqr,perfect}}.expected.json beside the case"
                )),
            });
        }
    }
    Ok(reports)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nonfinite_tokens_become_null_outside_strings() {
        let s = nonfinite_to_null(r#"{"a": [NaN, -Infinity, 1.0, Infinity], "NaN": "x NaN"}"#);
        assert_eq!(s, r#"{"a": [null, null, 1.0, null], "NaN": "x NaN"}"#);
    }
}
