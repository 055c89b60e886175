//! The environment's configuration: vehicle, agents, action scaling, observation, reward
//! weights, termination, autoreset, episode sampling and start-state perturbation. Every
//! field has the default documented in `docs/rl-env.md`; the whole struct is serde so that
//! checkpoints and the Python bindings carry it.

#[cfg(doc)]
use super::comfort_excess;
use super::MAX_TRACKING_HORIZON;
use super::{AutoresetMode, RlError};
use crate::dynamics::{ActuatorConfig, Command, VehicleModel};
use crate::tracker::ClassicTracker;
use serde::{Deserialize, Serialize};

/// How actions in [-1, 1] map to physical commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionConfig {
    /// Acceleration at action 1 [m/s^2] (action -1 gives minus this).
    pub accel_scale: f64,
    /// Steering rate at action 1 [rad/s].
    pub steering_rate_scale: f64,
    /// A residual policy: the command is the base tracker's command for the observed plan
    /// ([`base_tracker`](Self::base_tracker), nuPlan's LQR by default; default parameters,
    /// from the same state and plan) plus the scaled action, so that action 0 drives exactly
    /// as that tracker does. Left out of the configuration's JSON when off.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub residual_lqr: bool,
    /// The tracker whose command `residual_lqr` adds the action to and
    /// `observation.lqr_command` observes. Left out of the JSON when LQR (the default), so
    /// that earlier checkpoints' configurations read as before.
    #[serde(skip_serializing_if = "BaseTracker::is_lqr")]
    pub base_tracker: BaseTracker,
}

/// The classical tracker a residual adapter builds on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseTracker {
    /// nuPlan's LQR tracker.
    #[default]
    Lqr,
    /// nuPlan's iLQR tracker.
    Ilqr,
    /// iLQR's acceleration with LQR's steering rate ([`SplitTracker`](crate::tracker::SplitTracker)).
    IlqrLqr,
}

impl BaseTracker {
    fn is_lqr(&self) -> bool {
        *self == Self::Lqr
    }

    /// A tracker of this kind with nuPlan's default parameters.
    pub fn build(&self) -> ClassicTracker {
        match self {
            Self::Lqr => ClassicTracker::Lqr(Box::default()),
            Self::Ilqr => ClassicTracker::Ilqr(Box::default()),
            Self::IlqrLqr => ClassicTracker::Split(Box::default()),
        }
    }
}

impl ActionConfig {
    /// The command for the action `u` (each component in [-1, 1]): the scaled action, plus
    /// `lqr` (LQR's command for the observed plan) where [`residual_lqr`](Self::residual_lqr)
    /// is on; `lqr` is not read otherwise.
    pub fn command(&self, u: [f64; 2], lqr: Command) -> Command {
        let scaled = Command::new(u[0] * self.accel_scale, u[1] * self.steering_rate_scale);
        if self.residual_lqr {
            lqr + scaled
        } else {
            scaled
        }
    }
}

impl Default for ActionConfig {
    fn default() -> Self {
        Self {
            accel_scale: 5.0,
            steering_rate_scale: 1.0,
            residual_lqr: false,
            base_tracker: BaseTracker::Lqr,
        }
    }
}

/// What the observation holds (beyond the fixed part: the plan and the ego state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    /// Times ahead of the current iteration at which the plan is sampled [s].
    pub plan_times_s: Vec<f64>,
    /// Number of nearest agents to include (0 = none).
    pub agents: usize,
    /// Only agents within this distance of the ego are included [m].
    pub agent_radius_m: f64,
    /// Number of points of the nearest lane's centre line ahead of the ego (0 = none).
    pub lane_points: usize,
    /// Spacing of the lane points [m].
    pub lane_spacing_m: f64,
    /// Also sample the previous plan at the same times (the current plan's values until an
    /// episode has one). Left out of the layout's name when off, so that the layouts of
    /// earlier checkpoints stay valid.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub previous_plan: bool,
    /// Also observe nuPlan's LQR command for the plan from the current state (acceleration
    /// [m/s^2], steering rate [rad/s]; default LQR parameters). Left out of the layout's
    /// name when off.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub lqr_command: bool,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        let mut plan_times_s: Vec<f64> = (1..=10).map(|i| f64::from(i) / 10.0).collect();
        plan_times_s.extend([1.5, 2.0, 3.0, 4.0]);
        Self {
            plan_times_s,
            agents: 0,
            agent_radius_m: 50.0,
            lane_points: 0,
            lane_spacing_m: 2.0,
            previous_plan: false,
            lqr_command: false,
        }
    }
}

/// What the reward's tracking term compares the ego with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingTarget {
    /// The plan's position for the time the step lands on (the paper's).
    #[default]
    Plan,
    /// The logged expert's position at that time: behind a learned planner the adapter is
    /// paid for driving as the expert drove, from the planner's plans (it still observes
    /// only the plan and the ego). Needs `reward.tracking_horizon` 1.
    Expert,
}

impl TrackingTarget {
    fn is_plan(&self) -> bool {
        *self == Self::Plan
    }
}

/// The reward's weights and thresholds (the paper's table by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Weight of `exp(-tracking_scale * ||p - p*||)`.
    pub tracking: f64,
    /// The tracking term's scale [1/m].
    pub tracking_scale: f64,
    /// Weight of `||u||^2` (normalised action).
    pub action: f64,
    /// Weight of `||u - u_prev||^2` (normalised actions of consecutive steps).
    pub action_rate: f64,
    /// Weight of `1(a_x > accel_threshold)`.
    pub accel_limit: f64,
    /// Longitudinal acceleration bound [m/s^2].
    pub accel_threshold: f64,
    /// Weight of `1(|jerk| > jerk_threshold)`.
    pub jerk_limit: f64,
    /// Longitudinal jerk bound [m/s^3].
    pub jerk_threshold: f64,
    /// Weight of `1(|yaw rate| > yaw_rate_threshold)`.
    pub yaw_rate: f64,
    /// Yaw-rate bound [rad/s].
    pub yaw_rate_threshold: f64,
    /// Number of plans the tracking term compares the ego with (1 = the paper's: the
    /// current plan's position for the time the step lands on). With H > 1 the term is
    /// the mean of `exp(-tracking_scale * d_j)` over the positions that the plans made
    /// j = 0..H-1 steps earlier predicted for that time, so that consistent intent pays
    /// and one plan's jitter does not (at most [`MAX_TRACKING_HORIZON`]).
    pub tracking_horizon: usize,
    /// Weight of the continuous comfort penalty [`comfort_excess`] (nuPlan's six bounds;
    /// 0 = off, the paper's).
    pub comfort: f64,
    /// Reward added at a step that terminates the episode (deviation, at-fault collision,
    /// off road; 0 = none, the paper's).
    pub termination: f64,
    /// What the tracking term (and `termination.max_deviation_m`) measures the distance
    /// to: the plan (the paper's) or the logged expert. Left out of the JSON when `plan`.
    #[serde(skip_serializing_if = "TrackingTarget::is_plan")]
    pub tracking_target: TrackingTarget,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            tracking: 1.0,
            tracking_scale: 15.0,
            action: -0.01,
            action_rate: -0.1,
            accel_limit: -1.0,
            accel_threshold: 2.4,
            jerk_limit: -1.0,
            jerk_threshold: 4.0,
            yaw_rate: -0.5,
            yaw_rate_threshold: 0.95,
            tracking_horizon: 1,
            comfort: 0.0,
            termination: 0.0,
            tracking_target: TrackingTarget::Plan,
        }
    }
}

/// When an episode ends before its scenario does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// Terminate when the ego's rear axle is farther than this from the planned position
    /// for the same time [m] (`None`: never).
    pub max_deviation_m: Option<f64>,
    /// Terminate at an at-fault collision (nuPlan's classes; a lateral contact counts as
    /// at fault).
    pub collision: bool,
    /// Terminate when a corner of the ego leaves the drivable area by more than
    /// `off_road_margin_m` (costs about 3 us a step: off by default).
    pub off_road: bool,
    /// Margin of the off-road test [m] (nuPlan's drivable-area compliance uses 0.3).
    pub off_road_margin_m: f64,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        Self {
            max_deviation_m: Some(4.0),
            collision: true,
            off_road: false,
            off_road_margin_m: 0.3,
        }
    }
}

/// How each env picks its next scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeOrder {
    /// Uniformly at random from the env's seeded generator.
    #[default]
    Random,
    /// Env `i` runs scenarios `i, i + N, i + 2N, ...` (wrapping), for evaluation.
    Sequential,
}

/// Random offsets of the start state (uniform in `[-x, x]` for each bound), to teach
/// recovery.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Perturbation {
    /// Lateral offset bound [m].
    pub lateral_m: f64,
    /// Heading offset bound [rad].
    pub heading_rad: f64,
    /// Speed offset bound [m/s] (the speed stays non-negative).
    pub speed_mps: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            lateral_m: 0.5,
            heading_rad: 0.1,
            speed_mps: 1.0,
        }
    }
}

/// Random errors of every plan the env's tracker sees, drawn afresh for each plan (normal,
/// zero mean, each clipped to three standard deviations): behind log replay they imitate a
/// learned planner's plan-to-plan disagreement, which `gapsim simulate` reports. A plan's
/// future poses (after the current time) are turned by the rotation about its pose at the
/// current time, their distances from it scaled by one plus the speed error, then shifted
/// along and across that pose's heading; their headings take the rotation and the heading
/// error. The pose at the current time stays. The reward's tracking targets are the
/// perturbed plans, or with `clean_targets` the plans before the noise (the tracker then
/// learns to follow what the noisy plans have in common). The defaults are the sizes
/// measured behind PlanTF (docs/rl-adapter.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanNoise {
    /// Standard deviation of the shift along the heading [m].
    pub longitudinal_m: f64,
    /// Standard deviation of the sideways shift [m].
    pub lateral_m: f64,
    /// Standard deviation of the rotation of the path [rad].
    pub rotation_rad: f64,
    /// Standard deviation of an error of the poses' headings alone [rad].
    pub heading_rad: f64,
    /// Standard deviation of the relative distance (speed) error.
    pub speed_ratio: f64,
    /// Pay the tracking reward for the plans before the noise (the observation still shows
    /// the perturbed ones).
    pub clean_targets: bool,
}

impl Default for PlanNoise {
    fn default() -> Self {
        // consecutive refine20-s2 PlanTF plans behind LQR on synth-test14-random disagree
        // by RMS 0.077 m along / 0.034 m across / 0.034 rad at 0.1 s ahead and 0.48 m /
        // 0.22 m / 0.039 rad at 4 s: independent draws per plan disagree by sqrt(2) sigma
        Self {
            longitudinal_m: 0.05,
            lateral_m: 0.025,
            rotation_rad: 0.005,
            heading_rad: 0.025,
            speed_ratio: 0.01,
            clean_targets: false,
        }
    }
}

/// The whole configuration of a [`VecEnv`](super::VecEnv).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Vehicle model by name (`kinematic`, `dynamic`).
    pub vehicle_model: String,
    /// Actuator stage before the vehicle model (none by default).
    pub actuator: ActuatorConfig,
    /// IDM agents (reactive) instead of log replay.
    pub reactive_agents: bool,
    /// Action scaling.
    pub action: ActionConfig,
    /// Observation contents.
    pub observation: ObservationConfig,
    /// Reward weights.
    pub reward: RewardWeights,
    /// Termination.
    pub termination: TerminationConfig,
    /// Autoreset mode.
    pub autoreset: AutoresetMode,
    /// Scenario sampling.
    pub order: EpisodeOrder,
    /// Start episodes at a uniformly random iteration of their scenario (instead of 0).
    pub random_start: bool,
    /// Start-state perturbation (none by default).
    pub perturbation: Option<Perturbation>,
    /// Plan errors (none by default).
    pub plan_noise: Option<PlanNoise>,
    /// Compute nuPlan's closed-loop score of full episodes (records the run; allocates).
    pub episode_metrics: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            vehicle_model: "kinematic".into(),
            actuator: ActuatorConfig::default(),
            reactive_agents: false,
            action: ActionConfig::default(),
            observation: ObservationConfig::default(),
            reward: RewardWeights::default(),
            termination: TerminationConfig::default(),
            autoreset: AutoresetMode::NextStep,
            order: EpisodeOrder::Random,
            random_start: false,
            perturbation: None,
            plan_noise: None,
            episode_metrics: false,
        }
    }
}

fn bad(field: &'static str, problem: impl Into<String>) -> RlError {
    RlError::Config {
        field,
        problem: problem.into(),
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), RlError> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(bad(field, format!("must be a positive number, got {v}")))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), RlError> {
    if v >= 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(bad(
            field,
            format!("must be a non-negative number, got {v}"),
        ))
    }
}

impl EnvConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RlError> {
        self.vehicle()?;
        self.actuator
            .validate()
            .map_err(|e| bad("actuator", e.to_string()))?;
        positive("action.accel_scale", self.action.accel_scale)?;
        positive(
            "action.steering_rate_scale",
            self.action.steering_rate_scale,
        )?;
        let o = &self.observation;
        if !self.action.base_tracker.is_lqr() && !self.action.residual_lqr && !o.lqr_command {
            return Err(bad(
                "action.base_tracker",
                "is read only with `action.residual_lqr` or `observation.lqr_command`; set one",
            ));
        }
        if o.plan_times_s.is_empty() {
            return Err(bad("observation.plan_times_s", "must not be empty"));
        }
        for &t in &o.plan_times_s {
            if !(t.is_finite() && (0.0..=8.0).contains(&t)) {
                return Err(bad(
                    "observation.plan_times_s",
                    format!("times must lie in [0, 8] s (the planners' horizon), got {t}"),
                ));
            }
        }
        if o.agents > 64 {
            return Err(bad("observation.agents", "at most 64"));
        }
        if o.lane_points > 64 {
            return Err(bad("observation.lane_points", "at most 64"));
        }
        positive("observation.agent_radius_m", o.agent_radius_m)?;
        positive("observation.lane_spacing_m", o.lane_spacing_m)?;
        let r = &self.reward;
        for (name, v) in [
            ("reward.tracking", r.tracking),
            ("reward.action", r.action),
            ("reward.action_rate", r.action_rate),
            ("reward.accel_limit", r.accel_limit),
            ("reward.jerk_limit", r.jerk_limit),
            ("reward.yaw_rate", r.yaw_rate),
            ("reward.comfort", r.comfort),
            ("reward.termination", r.termination),
        ] {
            if !v.is_finite() {
                return Err(bad(name, format!("must be finite, got {v}")));
            }
        }
        non_negative("reward.tracking_scale", r.tracking_scale)?;
        positive("reward.accel_threshold", r.accel_threshold)?;
        positive("reward.jerk_threshold", r.jerk_threshold)?;
        positive("reward.yaw_rate_threshold", r.yaw_rate_threshold)?;
        if !(1..=MAX_TRACKING_HORIZON).contains(&r.tracking_horizon) {
            return Err(bad(
                "reward.tracking_horizon",
                format!(
                    "must lie in 1..={MAX_TRACKING_HORIZON} plans, got {}",
                    r.tracking_horizon
                ),
            ));
        }
        if r.tracking_target == TrackingTarget::Expert && r.tracking_horizon != 1 {
            return Err(bad(
                "reward.tracking_horizon",
                format!(
                    "must be 1 with `tracking_target: expert` (the log is one consistent target), got {}",
                    r.tracking_horizon
                ),
            ));
        }
        if let Some(d) = self.termination.max_deviation_m {
            positive("termination.max_deviation_m", d)?;
        }
        non_negative(
            "termination.off_road_margin_m",
            self.termination.off_road_margin_m,
        )?;
        if let Some(p) = &self.perturbation {
            non_negative("perturbation.lateral_m", p.lateral_m)?;
            non_negative("perturbation.heading_rad", p.heading_rad)?;
            non_negative("perturbation.speed_mps", p.speed_mps)?;
        }
        if let Some(n) = &self.plan_noise {
            non_negative("plan_noise.longitudinal_m", n.longitudinal_m)?;
            non_negative("plan_noise.lateral_m", n.lateral_m)?;
            non_negative("plan_noise.rotation_rad", n.rotation_rad)?;
            non_negative("plan_noise.heading_rad", n.heading_rad)?;
            non_negative("plan_noise.speed_ratio", n.speed_ratio)?;
            if n.speed_ratio > 0.25 {
                return Err(bad(
                    "plan_noise.speed_ratio",
                    format!(
                        "at most 0.25 (clipped at three standard deviations, a plan keeps moving forward), got {}",
                        n.speed_ratio
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The vehicle model named by `vehicle_model`.
    pub fn vehicle(&self) -> Result<VehicleModel, RlError> {
        VehicleModel::from_name(&self.vehicle_model).ok_or_else(|| {
            bad(
                "vehicle_model",
                format!(
                    "must be one of {}, got `{}`",
                    VehicleModel::NAMES.join(", "),
                    self.vehicle_model
                ),
            )
        })
    }
}
