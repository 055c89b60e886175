//! nuPlan's closed-loop score (CLS, spec section 7): the eight metrics of a run combined
//! into its score, and the entry points that score a simulation history.

use super::{
    collisions, comfort, compliance, open_loop_score, progress, ttc, Context, MetricResult, Samples,
};
use crate::scenario::Scenario;
use crate::sim::{SimMode, SimulationHistory};

/// The CLS metrics of spec section 7 and the combined score.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopScore {
    /// Multiplier: at-fault collisions (series: 1 at an at-fault collision, else 0).
    pub no_ego_at_fault_collisions: MetricResult,
    /// Multiplier: corners at most 0.3 m outside the drivable area (series: the largest
    /// distance of a corner outside it, capped at 1 m).
    pub drivable_area_compliance: MetricResult,
    /// Multiplier: progress against the lane direction (series: progress along the lane
    /// baseline over the trailing 1 s).
    pub driving_direction_compliance: MetricResult,
    /// Multiplier: progress ratio at least 0.2 (series: the same as the progress metric).
    pub ego_is_making_progress: MetricResult,
    /// Weight 5: progress along the expert route relative to the expert's (series: the ego's
    /// progress along the route per sample, nuPlan's time series).
    pub ego_progress_along_expert_route: MetricResult,
    /// Weight 5: time to collision above 0.95 s (series: TTC, infinite when none).
    pub time_to_collision_within_bound: MetricResult,
    /// Weight 4: overspeed integral (series: speed above the limit).
    pub speed_limit_compliance: MetricResult,
    /// Weight 2: comfort bounds (series: 1 where every bound holds, else 0).
    pub ego_is_comfortable: MetricResult,
    /// multipliers x weighted average, in [0, 1] (spec: product of the 4 multipliers times (5 progress + 5 TTC + 4 speed + 2 comfort)/16)
    pub score: f64,
}

impl ClosedLoopScore {
    /// The eight metrics in declaration order.
    pub fn metrics(&self) -> [&MetricResult; 8] {
        [
            &self.no_ego_at_fault_collisions,
            &self.drivable_area_compliance,
            &self.driving_direction_compliance,
            &self.ego_is_making_progress,
            &self.ego_progress_along_expert_route,
            &self.time_to_collision_within_bound,
            &self.speed_limit_compliance,
            &self.ego_is_comfortable,
        ]
    }
}

/// Why nuPlan's metric engine would fail on a history (it then scores no metric of the
/// scenario, `metric_engine.py:116-119`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricFailure {
    /// `speed_limit_compliance` met a route entry of several objects whose first is a lane
    /// (nuPlan: `assert len(...) == 1`; nuPlan maps connect lanes only through connectors).
    #[error(
        "speed_limit_compliance: at sample {sample} the ego centre is in lane {lane} and {others} more lane(s)/connector(s) (nuPlan asserts a single lane)"
    )]
    SeveralObjectsWithLane {
        /// The history sample.
        sample: usize,
        /// The first object, a lane.
        lane: u32,
        /// How many more objects the entry holds.
        others: usize,
    },
    /// `speed_limit_compliance`: the ego centre is in lane connectors none of which has an
    /// incoming or outgoing lane (nuPlan takes the `max` of no limits).
    #[error("speed_limit_compliance: at sample {sample} the ego centre is in connectors without incoming or outgoing lanes")]
    ConnectorWithoutEdges {
        /// The history sample.
        sample: usize,
    },
    /// `ego_progress_along_expert_route`: the expert's centre is in no lane or connector at
    /// any state, so nuPlan's route linked list is empty and its progress computer fails.
    #[error(
        "ego_progress_along_expert_route: the expert's centre is never in a lane or connector"
    )]
    NoExpertRoute,
}

/// The score of a simulation run in `mode`, with what it is made of as (name, value)
/// pairs: the open-loop score with its errors (ade, fde, ahe, fhe, miss as 0/1), or the
/// closed-loop score with its eight metrics.
pub fn score_run(
    mode: SimMode,
    scenario: &Scenario,
    history: &SimulationHistory,
) -> (Vec<(&'static str, f64)>, f64) {
    match mode {
        SimMode::OpenLoop => {
            let o = open_loop_score(scenario, history);
            let miss = if o.miss { 1.0 } else { 0.0 };
            let parts = vec![
                ("ade", o.ade),
                ("fde", o.fde),
                ("ahe", o.ahe),
                ("fhe", o.fhe),
                ("miss", miss),
            ];
            (parts, o.score)
        }
        SimMode::ClosedLoopNonReactive | SimMode::ClosedLoopReactive => {
            let c = closed_loop_score(scenario, history);
            let parts = c.metrics().iter().map(|m| (m.name, m.score)).collect();
            (parts, c.score)
        }
    }
}

/// Computes the closed-loop score of a simulated scenario.
///
/// The history is scored as nuPlan's `SimulationHistory` of the same run: nuPlan records a
/// sample only before each step, so the state reached by the last step is not scored
/// (a run of N steps gives N samples, iterations 0..N-1), while the expert is the log from
/// the first iteration on, one state longer (see [`score_samples`]). Where nuPlan's metric
/// engine would fail ([`MetricFailure`]), this falls back as [`try_closed_loop_score`]
/// documents for `lenient` scoring: the first object's speed limit, full progress.
pub fn closed_loop_score(scenario: &Scenario, history: &SimulationHistory) -> ClosedLoopScore {
    score(scenario, &Samples::of_run(history), false).expect("lenient scoring does not fail")
}

/// Like [`closed_loop_score`], but fails where nuPlan's metric engine fails.
pub fn try_closed_loop_score(
    scenario: &Scenario,
    history: &SimulationHistory,
) -> Result<ClosedLoopScore, MetricFailure> {
    score(scenario, &Samples::of_run(history), true)
}

/// Scores `history` as nuPlan's simulation history itself: every ego state of it is a
/// sample (`history.ego[k]` at scenario frame `history.first_frame + k`), the expert is
/// `scenario.ego[first_frame ..= first_frame + K]` for K samples (K + 1 states, fewer where
/// the log ends earlier). Fails where nuPlan's metric engine fails.
pub fn score_samples(
    scenario: &Scenario,
    history: &SimulationHistory,
) -> Result<ClosedLoopScore, MetricFailure> {
    score(scenario, &Samples::all(history), true)
}

fn score(
    scenario: &Scenario,
    samples: &Samples,
    strict: bool,
) -> Result<ClosedLoopScore, MetricFailure> {
    let ctx = Context::new(scenario, samples);
    let collisions = collisions::at_fault_collisions(&ctx);
    let drivable = compliance::drivable_area(&ctx);
    let direction = compliance::driving_direction(&ctx);
    let (progress, making_progress) = progress::progress_along_route(&ctx, strict)?;
    let ttc = ttc::time_to_collision(&ctx, &collisions);
    let speed = compliance::speed_limit(&ctx, strict)?;
    let comfort = comfort::ego_is_comfortable(&ctx);
    let score = combine_cls(
        [
            collisions.result.score,
            drivable.score,
            making_progress.score,
            direction.score,
        ],
        progress.score,
        ttc.score,
        speed.score,
        comfort.score,
    );
    Ok(ClosedLoopScore {
        no_ego_at_fault_collisions: collisions.result,
        drivable_area_compliance: drivable,
        driving_direction_compliance: direction,
        ego_is_making_progress: making_progress,
        ego_progress_along_expert_route: progress,
        time_to_collision_within_bound: ttc,
        speed_limit_compliance: speed,
        ego_is_comfortable: comfort,
        score,
    })
}

/// Combines metric scores as nuPlan does (exposed separately so it can be tested on its own).
///
/// `multipliers` are at-fault collisions, drivable area, making progress and driving
/// direction (their product scales the result); the others are averaged with weights 5
/// (progress), 5 (TTC), 4 (speed limit) and 2 (comfort).
pub fn combine_cls(
    multipliers: [f64; 4],
    progress: f64,
    ttc: f64,
    speed_limit: f64,
    comfort: f64,
) -> f64 {
    let product: f64 = multipliers.iter().product();
    product * (5.0 * progress + 5.0 * ttc + 4.0 * speed_limit + 2.0 * comfort) / 16.0
}
