//! Metric conformance cases (`spec/metric-conformance.md`): the `gapsim-metric-case/1`
//! input (a scenario and the ego states of a simulation history), scoring it as nuPlan's
//! metric engine does ([`score_samples`]), the `gapsim-metric-result/1` output, and the
//! comparison with nuPlan's own result (`CASE.nuplan.expected.json`).

use super::{combine_cls, score_samples, ClosedLoopScore, MetricFailure, MetricResult};
use crate::scenario::{load_scenario, Scenario, SCENARIO_FORMAT};
use crate::sim::{AgentInfo, SimulationHistory};
use crate::state::EgoState;
use serde::{Deserialize, Serialize, Serializer};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Format tag of a case file.
pub const METRIC_CASE_FORMAT: &str = "gapsim-metric-case/1";
/// Format tag of a result file.
pub const METRIC_RESULT_FORMAT: &str = "gapsim-metric-result/1";
/// The only simulation mode of the cases: the scenario's logged agents.
pub const CASE_MODE: &str = "closed_loop_nonreactive_agents";
/// nuPlan's aggregator of the closed-loop non-reactive challenge.
const AGGREGATOR: &str = "closed_loop_nonreactive_agents_weighted_average";
/// Tolerance on progress ratios, speed scores and the scenario score.
pub const SCORE_TOLERANCE: f64 = 1e-9;
/// Tolerance on TTC values (grid values 0.1 k).
pub const TTC_TOLERANCE: f64 = 1e-12;
/// Suffix of nuPlan's result beside a case.
pub const EXPECTED_SUFFIX: &str = ".nuplan.expected.json";

/// Why a case or result file could not be used.
#[derive(Debug, Error)]
pub enum MetricCaseError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not JSON of the expected shape (serde names the field).
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message.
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
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    format: String,
    name: String,
    #[serde(default)]
    description: String,
    scenario: serde_json::Value,
    mode: String,
    first_frame: Option<usize>,
    ego_states: Vec<EgoState>,
}

/// A validated metric conformance case.
#[derive(Debug, Clone)]
pub struct MetricCase {
    /// Case name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// The scenario (map, expert log, logged agents).
    pub scenario: Scenario,
    /// Scenario frame of `ego_states[0]`.
    pub first_frame: usize,
    /// The history's ego states (K >= 2), `ego_states[k]` at frame `first_frame + k`.
    pub ego_states: Vec<EgoState>,
}

fn field_error(
    path: &Path,
    field: impl Into<String>,
    problem: impl Into<String>,
) -> MetricCaseError {
    MetricCaseError::Field {
        path: path.to_owned(),
        field: field.into(),
        problem: problem.into(),
    }
}

fn read_text(path: &Path) -> Result<String, MetricCaseError> {
    std::fs::read_to_string(path).map_err(|source| MetricCaseError::Io {
        path: path.to_owned(),
        source,
    })
}

fn json_error(path: &Path, e: impl std::fmt::Display) -> MetricCaseError {
    MetricCaseError::Json {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

impl MetricCase {
    /// Reads and validates a case file; a scenario given as a path is read relative to the
    /// case file's folder.
    pub fn load(path: &Path) -> Result<Self, MetricCaseError> {
        let raw: RawCase =
            serde_json::from_str(&read_text(path)?).map_err(|e| json_error(path, e))?;
        let err = |field: &str, problem: String| field_error(path, field, problem);
        if raw.format != METRIC_CASE_FORMAT {
            return Err(err(
                "format",
                format!(
                    "expected \"{METRIC_CASE_FORMAT}\", found \"{}\"",
                    raw.format
                ),
            ));
        }
        if raw.mode != CASE_MODE {
            return Err(err(
                "mode",
                format!("expected \"{CASE_MODE}\", found \"{}\"", raw.mode),
            ));
        }
        let scenario = match raw.scenario {
            serde_json::Value::String(rel) => {
                let file = path.parent().unwrap_or(Path::new(".")).join(&rel);
                load_scenario(&file).map_err(|e| err("scenario", e.to_string()))?
            }
            value @ serde_json::Value::Object(_) => {
                let s: Scenario = serde_json::from_value(value)
                    .map_err(|e| err("scenario", format!("inline scenario: {e}")))?;
                if s.format != SCENARIO_FORMAT {
                    return Err(err(
                        "scenario.format",
                        format!("expected \"{SCENARIO_FORMAT}\", found \"{}\"", s.format),
                    ));
                }
                s.validate().map_err(|m| err("scenario", m))?;
                s
            }
            _ => {
                return Err(err(
                    "scenario",
                    "must be a path (string) or a scenario object".to_string(),
                ))
            }
        };
        let first_frame = raw.first_frame.unwrap_or(scenario.history_frames);
        let k = raw.ego_states.len();
        if k < 2 {
            return Err(err(
                "ego_states",
                format!("needs at least 2 states, has {k}"),
            ));
        }
        if first_frame + k > scenario.frames() {
            return Err(err(
                "ego_states",
                format!(
                    "{k} states from frame {first_frame} need {} frames, the scenario has {}",
                    first_frame + k,
                    scenario.frames()
                ),
            ));
        }
        for (i, s) in raw.ego_states.iter().enumerate() {
            if !s.is_finite() {
                return Err(err(
                    &format!("ego_states[{i}]"),
                    "has a non-finite value".into(),
                ));
            }
            let logged = scenario.ego[first_frame + i].time_us;
            if s.time_us != logged {
                return Err(err(
                    &format!("ego_states[{i}].time_us"),
                    format!(
                        "is {}, the scenario's frame {} is at {logged}",
                        s.time_us,
                        first_frame + i
                    ),
                ));
            }
        }
        Ok(Self {
            name: raw.name,
            description: raw.description,
            scenario,
            first_frame,
            ego_states: raw.ego_states,
        })
    }

    /// The simulation history nuPlan scores: sample k = `ego_states[k]` and the scenario's
    /// logged agents at frame `first_frame + k`.
    pub fn history(&self) -> SimulationHistory {
        let frames = self.first_frame..self.first_frame + self.ego_states.len();
        SimulationHistory {
            dt_us: self.scenario.dt_us,
            first_frame: self.first_frame,
            ego: self.ego_states.clone(),
            agent_info: self
                .scenario
                .agents
                .iter()
                .map(|a| AgentInfo {
                    id: a.id,
                    kind: a.kind,
                    length: a.length,
                    width: a.width,
                })
                .collect(),
            agents: frames
                .map(|f| self.scenario.agents.iter().map(|a| a.states[f]).collect())
                .collect(),
            plans: Vec::new(),
        }
    }

    /// Scores the case as nuPlan's metric engine and aggregator do.
    pub fn score(&self) -> MetricCaseResult {
        let outcome = score_samples(&self.scenario, &self.history());
        let expert_states =
            (self.scenario.frames() - self.first_frame).min(self.ego_states.len() + 1);
        MetricCaseResult::new(self, expert_states, outcome)
    }
}

/// A float written as a JSON number, or as `"inf"`, `"-inf"`, `"nan"` when not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JsonFloat(pub f64);

impl Serialize for JsonFloat {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            v if v.is_finite() => s.serialize_f64(v),
            v if v.is_nan() => s.serialize_str("nan"),
            v if v > 0.0 => s.serialize_str("inf"),
            _ => s.serialize_str("-inf"),
        }
    }
}

/// A metric's time series (only for metrics whose gapsim series is nuPlan's).
#[derive(Debug, Clone, Serialize)]
pub struct TimeSeries {
    /// Sample times [us].
    pub time_stamps: Vec<i64>,
    /// Values.
    pub values: Vec<JsonFloat>,
}

/// One metric of a result.
#[derive(Debug, Clone, Serialize)]
pub struct MetricEntry {
    /// nuPlan's metric name.
    pub computator: &'static str,
    /// Score in [0, 1].
    pub score: f64,
    /// The time series, where gapsim's equals nuPlan's.
    pub time_series: Option<TimeSeries>,
}

/// A weighted metric of the aggregator.
#[derive(Debug, Clone, Serialize)]
pub struct Weighted {
    /// Score.
    pub score: f64,
    /// Weight.
    pub weight: f64,
}

/// The aggregator's inputs.
#[derive(Debug, Clone, Serialize)]
pub struct ClsParts {
    /// The four multipliers.
    pub multiple_metrics: BTreeMap<&'static str, f64>,
    /// The four weighted metrics.
    pub weighted_metrics: BTreeMap<&'static str, Weighted>,
    /// The aggregator's name.
    pub aggregator: &'static str,
}

/// nuPlan's engine failure, in the expected file's shape.
#[derive(Debug, Clone, Serialize)]
pub struct EngineError {
    /// The failing metric.
    pub metric: &'static str,
    /// What failed.
    pub exception: String,
    /// What the engine does then.
    pub engine: &'static str,
}

/// What was scored.
#[derive(Debug, Clone, Serialize)]
pub struct Inputs {
    /// Scenario frame of the first sample.
    pub first_frame: usize,
    /// History samples K.
    pub ego_states: usize,
    /// Expert states (K + 1 where the log has them).
    pub expert_states: usize,
}

/// A `gapsim-metric-result/1` result.
#[derive(Debug, Clone, Serialize)]
pub struct MetricCaseResult {
    /// [`METRIC_RESULT_FORMAT`].
    pub format: &'static str,
    /// Case name.
    pub case: String,
    /// [`CASE_MODE`].
    pub mode: &'static str,
    /// The scenario's score in [0, 1] (none when the engine fails).
    pub score: Option<f64>,
    /// nuPlan's engine failure, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<EngineError>,
    /// The aggregator's inputs (none when the engine fails).
    pub cls: Option<ClsParts>,
    /// The eight CLS metrics by name (empty when the engine fails).
    pub metrics: BTreeMap<&'static str, MetricEntry>,
    /// What was scored.
    pub inputs: Inputs,
}

/// The metric of a failure.
fn failing_metric(f: &MetricFailure) -> &'static str {
    match f {
        MetricFailure::SeveralObjectsWithLane { .. }
        | MetricFailure::ConnectorWithoutEdges { .. } => "speed_limit_compliance",
        MetricFailure::NoExpertRoute => "ego_progress_along_expert_route",
    }
}

impl MetricCaseResult {
    fn new(
        case: &MetricCase,
        expert_states: usize,
        outcome: Result<ClosedLoopScore, MetricFailure>,
    ) -> Self {
        let inputs = Inputs {
            first_frame: case.first_frame,
            ego_states: case.ego_states.len(),
            expert_states,
        };
        let base = Self {
            format: METRIC_RESULT_FORMAT,
            case: case.name.clone(),
            mode: CASE_MODE,
            score: None,
            error: None,
            cls: None,
            metrics: BTreeMap::new(),
            inputs,
        };
        let c = match outcome {
            Err(f) => {
                return Self {
                    error: Some(EngineError {
                        metric: failing_metric(&f),
                        exception: f.to_string(),
                        engine: "Metric Engine failed: no metric of the scenario is scored",
                    }),
                    ..base
                }
            }
            Ok(c) => c,
        };
        let times: Vec<i64> = case.ego_states.iter().map(|s| s.time_us).collect();
        let series = |m: &MetricResult| TimeSeries {
            time_stamps: times.clone(),
            values: m.series.iter().copied().map(JsonFloat).collect(),
        };
        let with_series = [
            "driving_direction_compliance",
            "ego_progress_along_expert_route",
            "time_to_collision_within_bound",
            "speed_limit_compliance",
        ];
        let metrics = c
            .metrics()
            .into_iter()
            .map(|m| {
                let entry = MetricEntry {
                    computator: m.name,
                    score: m.score,
                    time_series: with_series.contains(&m.name).then(|| series(m)),
                };
                (m.name, entry)
            })
            .collect();
        let multipliers = [
            &c.no_ego_at_fault_collisions,
            &c.drivable_area_compliance,
            &c.ego_is_making_progress,
            &c.driving_direction_compliance,
        ];
        let weighted = [
            (&c.ego_progress_along_expert_route, 5.0),
            (&c.time_to_collision_within_bound, 5.0),
            (&c.speed_limit_compliance, 4.0),
            (&c.ego_is_comfortable, 2.0),
        ];
        let cls = ClsParts {
            multiple_metrics: multipliers.iter().map(|m| (m.name, m.score)).collect(),
            weighted_metrics: weighted
                .iter()
                .map(|(m, w)| {
                    (
                        m.name,
                        Weighted {
                            score: m.score,
                            weight: *w,
                        },
                    )
                })
                .collect(),
            aggregator: AGGREGATOR,
        };
        let score = combine_cls(
            multipliers.map(|m| m.score),
            c.ego_progress_along_expert_route.score,
            c.time_to_collision_within_bound.score,
            c.speed_limit_compliance.score,
            c.ego_is_comfortable.score,
        );
        Self {
            score: Some(score),
            cls: Some(cls),
            metrics,
            ..base
        }
    }

    /// The result as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a result serializes")
    }
}

/// The eight CLS metrics, and whether each is a 0 / 0.5 / 1 score compared exactly.
const CLS_METRICS: [(&str, bool); 8] = [
    ("no_ego_at_fault_collisions", true),
    ("drivable_area_compliance", true),
    ("driving_direction_compliance", true),
    ("ego_is_making_progress", true),
    ("ego_progress_along_expert_route", false),
    ("time_to_collision_within_bound", true),
    ("speed_limit_compliance", false),
    ("ego_is_comfortable", true),
];

/// What a comparison reads of nuPlan's result.
#[derive(Debug, Clone)]
pub struct ExpectedResult {
    /// The scenario score (none when nuPlan's engine failed).
    pub score: Option<f64>,
    /// nuPlan's engine failure, as written.
    pub error: Option<String>,
    /// Scores of the CLS metrics present.
    pub metrics: BTreeMap<String, f64>,
    /// The TTC series, if present.
    pub ttc: Option<Vec<f64>>,
}

/// A JSON number, boolean or non-finite string as a float.
fn json_f64(v: &serde_json::Value) -> Option<f64> {
    match v {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::Bool(b) => Some(f64::from(u8::from(*b))),
        serde_json::Value::String(s) => match s.as_str() {
            "inf" => Some(f64::INFINITY),
            "-inf" => Some(f64::NEG_INFINITY),
            "nan" => Some(f64::NAN),
            _ => None,
        },
        _ => None,
    }
}

impl ExpectedResult {
    /// Reads a `gapsim-metric-result/1` file (nuPlan's, or one `gapsim score` wrote).
    pub fn load(path: &Path) -> Result<Self, MetricCaseError> {
        let v: serde_json::Value =
            serde_json::from_str(&read_text(path)?).map_err(|e| json_error(path, e))?;
        let format = v.get("format").and_then(|f| f.as_str()).unwrap_or_default();
        if format != METRIC_RESULT_FORMAT {
            return Err(field_error(
                path,
                "format",
                format!("expected \"{METRIC_RESULT_FORMAT}\", found \"{format}\""),
            ));
        }
        let error = v
            .get("error")
            .filter(|e| !e.is_null())
            .map(|e| e.to_string());
        let score = v.get("score").and_then(json_f64);
        if error.is_none() && score.is_none() {
            return Err(field_error(
                path,
                "score",
                "must be a number when there is no \"error\"",
            ));
        }
        let mut metrics = BTreeMap::new();
        let mut ttc = None;
        if let Some(all) = v.get("metrics").and_then(|m| m.as_object()) {
            for (name, _) in CLS_METRICS {
                let Some(m) = all.get(name) else { continue };
                if let Some(s) = m.get("score").and_then(json_f64) {
                    metrics.insert(name.to_string(), s);
                }
                if name == "time_to_collision_within_bound" {
                    if let Some(values) =
                        m.pointer("/time_series/values").and_then(|x| x.as_array())
                    {
                        let parsed: Option<Vec<f64>> = values.iter().map(json_f64).collect();
                        ttc = Some(parsed.ok_or_else(|| {
                            field_error(
                                path,
                                format!("metrics.{name}.time_series.values"),
                                "must hold numbers or \"inf\"",
                            )
                        })?);
                    }
                }
            }
        }
        if error.is_none() {
            if let Some((missing, _)) = CLS_METRICS.iter().find(|(m, _)| !metrics.contains_key(*m))
            {
                return Err(field_error(
                    path,
                    format!("metrics.{missing}.score"),
                    "missing",
                ));
            }
        }
        Ok(Self {
            score,
            error,
            metrics,
            ttc,
        })
    }
}

/// Within `tol`, or both the same non-finite value.
fn same(a: f64, b: f64, tol: f64) -> bool {
    a == b || (a - b).abs() <= tol || (a.is_nan() && b.is_nan())
}

/// The differences between a result and nuPlan's (empty when they agree within the
/// tolerances: 0 / 0.5 / 1 scores exactly, progress and speed scores and the score within
/// [`SCORE_TOLERANCE`], TTC values within [`TTC_TOLERANCE`]).
pub fn compare(result: &MetricCaseResult, expected: &ExpectedResult) -> Vec<String> {
    let mut out = Vec::new();
    match (result.score, expected.score) {
        (Some(a), Some(b)) if !same(a, b, SCORE_TOLERANCE) => {
            out.push(format!("score {a} != nuPlan {b}"));
        }
        (None, Some(b)) => out.push(format!("no score ({:?}), nuPlan {b}", result.error)),
        _ => {}
    }
    for (name, exact) in CLS_METRICS {
        let (Some(got), Some(&want)) = (result.metrics.get(name), expected.metrics.get(name))
        else {
            continue;
        };
        let tol = if exact { 0.0 } else { SCORE_TOLERANCE };
        if !same(got.score, want, tol) {
            out.push(format!("{name} {} != nuPlan {want}", got.score));
        }
    }
    let got_ttc = result
        .metrics
        .get("time_to_collision_within_bound")
        .and_then(|m| m.time_series.as_ref());
    if let (Some(got), Some(want)) = (got_ttc, &expected.ttc) {
        if got.values.len() != want.len() {
            out.push(format!(
                "TTC series has {} values, nuPlan {}",
                got.values.len(),
                want.len()
            ));
        } else if let Some((k, (g, w))) = got
            .values
            .iter()
            .zip(want)
            .enumerate()
            .find(|(_, (g, w))| !same(g.0, **w, TTC_TOLERANCE))
        {
            out.push(format!("TTC at sample {k}: {} != nuPlan {w}", g.0));
        }
    }
    out
}

/// How one case of a folder compares with nuPlan.
#[derive(Debug)]
pub enum CaseOutcome {
    /// Every compared value agrees.
    Match,
    /// These values differ.
    Mismatch(Vec<String>),
    /// nuPlan's engine failed on the case (the expected file carries `"error"`); gapsim
    /// reported a failure too (`Some`) or scored it (`None`). Not compared.
    NuplanFailed(Option<String>),
    /// The case or its expected file could not be used.
    Unusable(String),
}

/// One case of a folder with its result.
#[derive(Debug)]
pub struct CaseReport {
    /// Case name (file stem).
    pub case: String,
    /// gapsim's result, when the case could be read.
    pub result: Option<MetricCaseResult>,
    /// The comparison.
    pub outcome: CaseOutcome,
}

impl CaseReport {
    /// False only for a mismatch or an unusable case.
    pub fn passes(&self) -> bool {
        matches!(
            self.outcome,
            CaseOutcome::Match | CaseOutcome::NuplanFailed(_)
        )
    }
}

/// Scores a case file and, when `NAME.nuplan.expected.json` lies beside it, compares.
pub fn check_case(path: &Path) -> CaseReport {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.strip_suffix(".json").unwrap_or(&name).to_string();
    let case = match MetricCase::load(path) {
        Ok(c) => c,
        Err(e) => {
            return CaseReport {
                case: stem,
                result: None,
                outcome: CaseOutcome::Unusable(e.to_string()),
            }
        }
    };
    let result = case.score();
    let expected_path = path.with_file_name(format!("{stem}{EXPECTED_SUFFIX}"));
    let outcome = match ExpectedResult::load(&expected_path) {
        Err(e) => CaseOutcome::Unusable(e.to_string()),
        Ok(expected) if expected.error.is_some() => {
            CaseOutcome::NuplanFailed(result.error.as_ref().map(|e| e.exception.clone()))
        }
        Ok(expected) => match compare(&result, &expected) {
            d if d.is_empty() => CaseOutcome::Match,
            d => CaseOutcome::Mismatch(d),
        },
    };
    CaseReport {
        case: stem,
        result: Some(result),
        outcome,
    }
}

/// Checks every case (`*.json` but `*.expected.json`) of a folder, in name order.
pub fn check_directory(dir: &Path) -> Result<Vec<CaseReport>, MetricCaseError> {
    let entries = std::fs::read_dir(dir).map_err(|source| MetricCaseError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut cases: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|e| e == "json")
                && !p.to_string_lossy().ends_with(".expected.json")
        })
        .collect();
    cases.sort();
    Ok(cases.iter().map(|p| check_case(p)).collect())
}
