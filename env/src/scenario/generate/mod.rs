//! Procedural generation of nuPlan-style scenarios: road layouts ([`layout`]), traffic and
//! the expert ego simulated together ([`world`]), one recipe per scenario type, the type
//! criteria measured on the generated log ([`tag`](crate::scenario::tag)), and deterministic suites.
//!
//! A scenario is generated from `(type, seed)`: the recipe draws a layout and traffic, the
//! world runs 3 s of warm-up and then logs 25.2 s at 10 Hz (2.1 s history, 15 s simulated,
//! 8 s future). The result is kept only if the expert is clean (no contact with any agent,
//! every ego corner within 0.3 m of the drivable area) and the log meets the type's
//! criteria; otherwise the next attempt (a seed derived from the first) is tried.

pub mod layout;
mod recipes;
mod world;

pub use world::{ego_box, LogNoise, Takeover};

use crate::map::MapError;
use crate::scenario::{Metadata, Scenario, ScenarioType, Suite, SCENARIO_FORMAT};
use crate::state::EgoState;
use crate::vehicle::VehicleParameters;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use thiserror::Error;

/// Version of the generator, recorded in every scenario and suite.
pub const GENERATOR_VERSION: &str = "gapsim-gen/1";
/// Frames of history before iteration 0 (2.1 s, nuPlan's 22-entry buffer).
pub const HISTORY_FRAMES: usize = 21;
/// Simulation iterations (15 s at 10 Hz).
pub const ITERATIONS: usize = 150;
/// Frames of future after the last iteration (8 s).
pub const FUTURE_FRAMES: usize = 80;
/// Attempts per scenario before giving up.
pub const MAX_ATTEMPTS: u64 = 40;
const WARMUP_FRAMES: usize = 30;

/// Why a scenario or suite could not be generated.
#[derive(Debug, Error)]
pub enum GenerateError {
    /// A layout could not be built.
    #[error("generator: {0}")]
    Map(#[from] MapError),
    /// No attempt produced a clean scenario meeting the type criteria.
    #[error("generator: no clean {ty} scenario from seed {seed} in {attempts} attempts (last: {reason})")]
    Exhausted {
        /// The type.
        ty: &'static str,
        /// The seed.
        seed: u64,
        /// Attempts made.
        attempts: u64,
        /// Why the last attempt was rejected.
        reason: String,
    },
    /// Unknown suite name.
    #[error("unknown suite '{0}': expected synth-test14-random, synth-val14 or synth-train")]
    UnknownSuite(String),
    /// A suite size out of range.
    #[error("scenarios per type: {0}, expected 1 to {MAX_PER_TYPE}")]
    PerType(usize),
}

/// Most scenarios per type of a generated suite (14 types: 140,000 scenarios, several
/// GB in memory; checked before anything is generated, and well below the 1,000,003 seeds
/// that each type's stream owns).
pub const MAX_PER_TYPE: usize = 10_000;

/// SplitMix64: derives independent seeds from (seed, stream).
pub fn mix(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Why a generated log was rejected, or `None` if it is clean and of type `t`.
pub fn rejection(s: &Scenario, t: ScenarioType) -> Option<String> {
    if let Some(c) = contact(s, 0..s.ego.len()) {
        return Some(c.to_string());
    }
    if !crate::scenario::tag::matches(s, t) {
        return Some(format!("log does not meet the {} criteria", t.name()));
    }
    None
}

/// The logged ego's first contact: an agent's box touched, or an ego corner 0.3 m or more
/// off the drivable area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    /// The ego box touches agent `id`'s at `frame`.
    Agent {
        /// The agent's id.
        id: u64,
        /// The frame.
        frame: usize,
    },
    /// An ego corner is off the drivable area at `frame`.
    OffRoad {
        /// The frame.
        frame: usize,
    },
}

impl std::fmt::Display for Contact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Agent { id, frame } => write!(f, "expert touches agent {id} at frame {frame}"),
            Self::OffRoad { frame } => {
                write!(f, "expert corner off the drivable area at frame {frame}")
            }
        }
    }
}

/// The first contact of the logged ego over `frames`.
fn contact(s: &Scenario, frames: std::ops::Range<usize>) -> Option<Contact> {
    for f in frames {
        let e = &s.ego[f];
        let eb = ego_box(e);
        for a in &s.agents {
            let st = a.states[f];
            if !st.valid {
                continue;
            }
            let ab = crate::geometry::OrientedBox::new(
                crate::geometry::Pose::new(st.x, st.y, st.heading),
                a.length,
                a.width,
            );
            if eb.intersects(&ab) {
                return Some(Contact::Agent { id: a.id, frame: f });
            }
        }
        for c in eb.corners() {
            if s.map.distance_outside_drivable(c, 1.0) >= 0.3 {
                return Some(Contact::OffRoad { frame: f });
            }
        }
    }
    None
}

/// Runs the recipe of `t` once with exactly `seed`, without the cleanliness and type checks
/// (for inspecting what a recipe produces; [`generate`] retries until the checks pass).
pub fn generate_unchecked(t: ScenarioType, seed: u64) -> Result<Scenario, GenerateError> {
    run_recipe(t, seed, None)
}

/// The recipe of `t` run with exactly `seed`, the expert taking over at `takeover`.
fn run_recipe(
    t: ScenarioType,
    seed: u64,
    takeover: Option<&Takeover>,
) -> Result<Scenario, GenerateError> {
    let frames = HISTORY_FRAMES + ITERATIONS + 1 + FUTURE_FRAMES;
    let dice = recipes::Dice::new(world::rng_for(seed));
    let w = recipes::build(t, &dice)?.world;
    let mut rng = dice.into_inner();
    let map = w.map.clone();
    let lc_path = w.ego.lane_change.map(|lc| lc.to_path);
    let mut route: Vec<u32> = Vec::new();
    for p in std::iter::once(w.ego.path).chain(lc_path) {
        for sp in &w.paths[p].spans {
            let rb = map.lane(sp.lane).roadblock;
            if !route.contains(&rb) {
                route.push(rb);
            }
        }
    }
    let logs = w.run(
        WARMUP_FRAMES,
        frames,
        LogNoise::default(),
        &mut rng,
        takeover,
    );
    let v = VehicleParameters::pacifica();
    Ok(Scenario {
        format: SCENARIO_FORMAT.to_owned(),
        name: format!("{}_{seed:016x}", t.name()),
        scenario_type: Some(t),
        dt_us: world::DT_US,
        history_frames: HISTORY_FRAMES,
        iterations: ITERATIONS,
        map,
        ego: logs.ego,
        ego_size: [v.length(), v.width],
        agents: logs.agents,
        traffic_lights: logs.lights,
        route,
        metadata: Metadata {
            source: "generator".into(),
            version: GENERATOR_VERSION.into(),
            seed: Some(seed),
            origin: None,
        },
    })
}

/// The expert's answer to the states another driver led the ego to (DAgger's label): the
/// generated `scenario` run again with the ego's log up to frame `frame` replaced by
/// `history` (its last state at `frame`, rear axle, the states 0.1 s apart), from where the
/// generator's expert drives on (its driver model, the same traffic and lights, the same
/// log noise after `frame`). Agents after `frame` react to that expert, as in any generated
/// log. The log is [`TakeoverLog::Unclean`] when the expert's continuation touches an
/// agent or leaves the drivable area within `horizon` frames after `frame`.
pub fn expert_takeover(
    scenario: &Scenario,
    frame: usize,
    history: &[EgoState],
    horizon: usize,
) -> Result<TakeoverLog, TakeoverError> {
    let refuse = |problem: String| TakeoverError {
        scenario: scenario.name.clone(),
        problem,
    };
    let meta = &scenario.metadata;
    if meta.source != "generator" || meta.version != GENERATOR_VERSION {
        return Err(refuse(format!(
            "only a scenario of this generator ({GENERATOR_VERSION}) has an expert to take over, this one is from {} {}",
            meta.source, meta.version
        )));
    }
    let (Some(t), Some(seed)) = (scenario.scenario_type, meta.seed) else {
        return Err(refuse("its metadata lack the type or the seed".into()));
    };
    let attempt = meta
        .origin
        .as_deref()
        .and_then(|o| o.strip_prefix("attempt "))
        .and_then(|a| a.parse::<u64>().ok())
        .ok_or_else(|| {
            refuse(format!(
                "metadata.origin is {:?}, expected \"attempt N\"",
                meta.origin
            ))
        })?;
    let Some(&now) = history.last() else {
        return Err(refuse("an empty ego history".into()));
    };
    if history.len() > frame + 1 || frame + horizon >= scenario.ego.len() {
        return Err(refuse(format!(
            "a history of {} states ending at frame {frame} with {horizon} frames after it does not fit the log's {} frames",
            history.len(),
            scenario.ego.len()
        )));
    }
    let takeover = Takeover { frame, ego: now };
    let mut s =
        run_recipe(t, mix(seed, attempt), Some(&takeover)).map_err(|e| refuse(e.to_string()))?;
    let start = frame + 1 - history.len();
    for (k, e) in history.iter().enumerate() {
        s.ego[start + k] = EgoState {
            time_us: s.ego[start + k].time_us,
            ..*e
        };
    }
    s.name.clone_from(&scenario.name);
    s.metadata.clone_from(&scenario.metadata);
    Ok(match contact(&s, frame + 1..frame + 1 + horizon) {
        None => TakeoverLog::Clean(Box::new(s)),
        Some(reason) => TakeoverLog::Unclean(reason),
    })
}

/// What [`expert_takeover`] gives.
#[derive(Debug, Clone)]
pub enum TakeoverLog {
    /// The log with the expert's continuation.
    Clean(Box<Scenario>),
    /// The continuation's first contact (no label from it).
    Unclean(Contact),
}

/// A scenario the expert cannot take over.
#[derive(Debug, Error)]
#[error("expert takeover of {scenario}: {problem}")]
pub struct TakeoverError {
    /// The scenario's name.
    pub scenario: String,
    /// What is wrong.
    pub problem: String,
}

/// Generates one clean scenario of type `t` from `seed`: attempts with seeds derived from
/// `seed` until one passes [`rejection`].
pub fn generate(t: ScenarioType, seed: u64) -> Result<Scenario, GenerateError> {
    let mut reason = String::new();
    for attempt in 0..MAX_ATTEMPTS {
        let mut s = generate_unchecked(t, mix(seed, attempt))?;
        match rejection(&s, t) {
            None => {
                s.name = format!("{}_{seed:016x}", t.name());
                s.metadata.seed = Some(seed);
                s.metadata.origin = Some(format!("attempt {attempt}"));
                return Ok(s);
            }
            Some(r) => reason = r,
        }
    }
    Err(GenerateError::Exhausted {
        ty: t.name(),
        seed,
        attempts: MAX_ATTEMPTS,
        reason,
    })
}

/// Scenarios per type of a named suite (`per_type_override` sizes synth-train).
pub fn suite_size(name: &str, per_type_override: Option<usize>) -> Result<usize, GenerateError> {
    match name {
        "synth-test14-random" => Ok(20),
        "synth-val14" => Ok(100),
        "synth-train" => match per_type_override.unwrap_or(300) {
            n @ 1..=MAX_PER_TYPE => Ok(n),
            n => Err(GenerateError::PerType(n)),
        },
        other => Err(GenerateError::UnknownSuite(other.to_owned())),
    }
}

/// The (type, scenario seed) pairs of the suite `name` with `seed` and `per_type` scenarios
/// of each type, in suite order: what [`generate_suite`] generates, without generating it
/// (to keep other scenario streams clear of a suite's seeds).
pub fn suite_jobs(name: &str, seed: u64, per_type: usize) -> Vec<(ScenarioType, u64)> {
    let suite_seed = mix(
        seed,
        name.bytes()
            .fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(b as u64)),
    );
    ScenarioType::ALL
        .iter()
        .enumerate()
        .flat_map(|(ti, &t)| {
            (0..per_type).map(move |i| (t, mix(suite_seed, (ti * 1_000_003 + i) as u64)))
        })
        .collect()
}

/// Generates a suite: `per_type` scenarios of each of the 14 types, in parallel, identical
/// for a seed whatever the thread count. `progress(done, total)` is called as scenarios finish.
pub fn generate_suite(
    name: &str,
    seed: u64,
    per_type: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Suite, GenerateError> {
    generate_suite_part(name, seed, per_type, 0..usize::MAX, progress)
}

/// The scenarios `range` (suite indices, clipped to the suite) of the suite
/// [`generate_suite`] generates, as a suite of the same name, seed and generator version:
/// parts of contiguous ranges, concatenated in order, are that suite (for generation on
/// several machines).
pub fn generate_suite_part(
    name: &str,
    seed: u64,
    per_type: usize,
    range: std::ops::Range<usize>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Suite, GenerateError> {
    if !(1..=MAX_PER_TYPE).contains(&per_type) {
        return Err(GenerateError::PerType(per_type));
    }
    let mut jobs = suite_jobs(name, seed, per_type);
    let end = range.end.min(jobs.len());
    jobs.truncate(end);
    jobs.drain(..range.start.min(end));
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let scenarios = jobs
        .par_iter()
        .map(|&(t, s)| {
            let r = generate(t, s);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            r
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Suite {
        name: name.to_owned(),
        seed,
        generator_version: GENERATOR_VERSION.to_owned(),
        scenarios,
    })
}
