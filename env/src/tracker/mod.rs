//! Trackers and controllers: how a planned [`Trajectory`] becomes the next ego state.
//!
//! A [`Tracker`] turns (ego state, trajectory) into a [`Command`] (acceleration, steering
//! rate): nuPlan's [`LqrTracker`] and [`IlqrTracker`] here (and [`SplitTracker`], iLQR's
//! acceleration with LQR's steering rate), the RL adapter elsewhere. A
//! [`Controller`] produces the next [`EgoState`]: either [`TwoStageController`] (a tracker, an
//! optional [`Actuator`] stage and a [`MotionModel`], nuPlan's two-stage controller) or
//! [`PerfectTracking`], which places the ego exactly on the trajectory and has no command.

mod fit;
mod ilqr;
mod lqr;
mod perfect;
mod split;

pub use fit::{FitPenalties, ProfileFit};
pub use ilqr::{IlqrParams, IlqrTracker, IlqrWarmStartParams};
pub use lqr::{LqrParams, LqrTracker};
pub use perfect::PerfectTracking;
pub use split::SplitTracker;

use crate::dynamics::{
    Actuator, ActuatorConfig, ActuatorError, Command, MotionModel, VehicleModel,
};
use crate::geometry::Pose;
use crate::state::EgoState;
use crate::trajectory::{Trajectory, TrajectoryError};
use thiserror::Error;

/// Why a tracker or controller could not produce its output.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrackError {
    /// The trajectory could not be queried (e.g. it does not cover the current time).
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The trajectory is too short for this tracker.
    #[error("{tracker}: the trajectory resamples to {got} poses, at least {needed} are needed")]
    TooShort {
        /// Which tracker.
        tracker: &'static str,
        /// Poses needed.
        needed: usize,
        /// Poses available.
        got: usize,
    },
    /// The solver hit a state it cannot handle.
    #[error("{tracker}: {reason}")]
    Solver {
        /// Which tracker.
        tracker: &'static str,
        /// What happened.
        reason: String,
    },
    /// A parameter is out of range.
    #[error("tracker parameter `{name}` must be {expected}, got {value}")]
    BadParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// The actuator stage is misconfigured.
    #[error(transparent)]
    Actuator(#[from] ActuatorError),
    /// Perfect tracking reached nuPlan's speed bound.
    #[error(
        "perfect tracking: speed {speed} m/s at t = {time_s} s is at or above the 50 m/s bound"
    )]
    TooFast {
        /// Speed [m/s].
        speed: f64,
        /// Time [s].
        time_s: f64,
    },
}

/// Turns the planned trajectory and the current ego state into a control command.
pub trait Tracker: Send {
    /// Prepares for a new episode (trackers with memory, such as the RL adapter's previous
    /// action, clear it; nuPlan's trackers have none).
    fn reset(&mut self) {}

    /// The command to apply from `current_us` to `next_us` (microseconds).
    fn track(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError>;
}

/// nuPlan's LQR or iLQR tracker, or the [`SplitTracker`] of the two, by value, chosen at run
/// time (the base command of a residual RL adapter, `action.base_tracker`).
#[derive(Debug, Clone)]
pub enum ClassicTracker {
    /// [`LqrTracker`] (both boxed: their fixed-size matrices differ in size by hundreds of
    /// bytes).
    Lqr(Box<LqrTracker>),
    /// [`IlqrTracker`].
    Ilqr(Box<IlqrTracker>),
    /// [`SplitTracker`].
    Split(Box<SplitTracker>),
}

impl Tracker for ClassicTracker {
    fn track(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        match self {
            Self::Lqr(t) => t.track(current_us, next_us, state, trajectory),
            Self::Ilqr(t) => t.track(current_us, next_us, state, trajectory),
            Self::Split(t) => t.track(current_us, next_us, state, trajectory),
        }
    }
}

impl<T: Tracker + ?Sized> Tracker for Box<T> {
    fn reset(&mut self) {
        (**self).reset();
    }

    fn track(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        (**self).track(current_us, next_us, state, trajectory)
    }
}

/// Produces the next ego state from the current one and the planned trajectory.
pub trait Controller: Send {
    /// Prepares for a new episode starting at `state` (clears actuator delay lines).
    fn reset(&mut self, state: &EgoState);
    /// The ego state at `next_us`, given the state at `current_us` and the trajectory.
    fn step(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<EgoState, TrackError>;
}

/// nuPlan's two-stage controller: tracker -> (actuator) -> motion model.
#[derive(Debug, Clone)]
pub struct TwoStageController<T, M> {
    /// The tracker.
    pub tracker: T,
    /// The motion model.
    pub model: M,
    actuator: Actuator,
}

impl<T: Tracker, M: MotionModel> TwoStageController<T, M> {
    /// A controller with no actuator stage.
    pub fn new(tracker: T, model: M) -> Self {
        Self {
            tracker,
            model,
            actuator: Actuator::new(ActuatorConfig::default()).expect("identity actuator"),
        }
    }

    /// A controller with an actuator stage (delay, saturation) before the motion model.
    pub fn with_actuator(
        tracker: T,
        model: M,
        actuator: ActuatorConfig,
    ) -> Result<Self, TrackError> {
        Ok(Self {
            tracker,
            model,
            actuator: Actuator::new(actuator)?,
        })
    }
}

impl<T: Tracker, M: MotionModel> Controller for TwoStageController<T, M> {
    fn reset(&mut self, state: &EgoState) {
        self.tracker.reset();
        self.actuator.reset(state);
    }

    fn step(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<EgoState, TrackError> {
        let command = self.tracker.track(current_us, next_us, state, trajectory)?;
        let applied = self.actuator.apply(command);
        Ok(self.model.propagate(state, applied, next_us - current_us))
    }
}

/// The controllers selectable by name, as `gapsim track --controller` accepts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// [`PerfectTracking`].
    Perfect,
    /// [`LqrTracker`] + motion model.
    Lqr,
    /// [`IlqrTracker`] + motion model.
    Ilqr,
    /// [`SplitTracker`] (iLQR's acceleration, LQR's steering rate) + motion model.
    IlqrLqr,
}

impl ControllerKind {
    /// nuPlan's controllers, in the order reports list them (the conformance cases cover
    /// these; [`IlqrLqr`](Self::IlqrLqr) is gapsim's).
    pub const ALL: [ControllerKind; 3] = [Self::Lqr, Self::Ilqr, Self::Perfect];

    /// Every name [`from_name`](Self::from_name) accepts.
    pub const NAMES: [&'static str; 4] = ["perfect", "lqr", "ilqr", "ilqr-lqr"];

    /// The kind of that name (one of [`NAMES`](Self::NAMES)).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "perfect" => Some(Self::Perfect),
            "lqr" => Some(Self::Lqr),
            "ilqr" => Some(Self::Ilqr),
            "ilqr-lqr" => Some(Self::IlqrLqr),
            _ => None,
        }
    }

    /// The name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Perfect => "perfect",
            Self::Lqr => "lqr",
            Self::Ilqr => "ilqr",
            Self::IlqrLqr => "ilqr-lqr",
        }
    }

    /// A controller of this kind with nuPlan's default parameters over `model`.
    pub fn build(
        &self,
        model: VehicleModel,
        actuator: ActuatorConfig,
    ) -> Result<Box<dyn Controller>, TrackError> {
        Ok(match self {
            Self::Perfect => Box::new(PerfectTracking),
            Self::Lqr => Box::new(TwoStageController::with_actuator(
                LqrTracker::default(),
                model,
                actuator,
            )?),
            Self::Ilqr => Box::new(TwoStageController::with_actuator(
                IlqrTracker::default(),
                model,
                actuator,
            )?),
            Self::IlqrLqr => Box::new(TwoStageController::with_actuator(
                SplitTracker::default(),
                model,
                actuator,
            )?),
        })
    }
}

/// Resamples the trajectory's poses every `dt` from its start to its end, adding one more
/// sample when it still fits within the end (nuPlan's
/// `get_interpolated_reference_trajectory_poses`). Times go to `times_s` (`us / 1e6`).
pub(crate) fn resample_poses(
    trajectory: &Trajectory,
    dt: f64,
    times_s: &mut Vec<f64>,
    poses: &mut Vec<Pose>,
) -> Result<(), TrajectoryError> {
    times_s.clear();
    poses.clear();
    let step = (dt * 1e6) as i64;
    let (start, end) = (trajectory.start_us(), trajectory.end_us());
    let mut t = start;
    let mut last = None;
    while t < end {
        times_s.push(t as f64 / 1e6);
        poses.push(trajectory.pose_at(t)?);
        last = Some(t);
        t += step;
    }
    // np.arange excludes the end; the last grid time plus one step is added if it fits.
    if let Some(last) = last {
        if last + step <= end {
            times_s.push((last + step) as f64 / 1e6);
            poses.push(trajectory.pose_at(last + step)?);
        }
    }
    Ok(())
}

/// Checks that a parameter is a positive finite number.
pub(crate) fn require_positive(name: &'static str, value: f64) -> Result<(), TrackError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(TrackError::BadParameter {
            name,
            value,
            expected: "a positive finite number",
        })
    }
}

fn check_command(tracker: &'static str, c: Command) -> Result<Command, TrackError> {
    if c.accel.is_finite() && c.steering_rate.is_finite() {
        Ok(c)
    } else {
        Err(TrackError::Solver {
            tracker,
            reason: format!(
                "non-finite command (accel {}, steering rate {})",
                c.accel, c.steering_rate
            ),
        })
    }
}
