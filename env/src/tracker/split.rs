//! A tracker that takes its longitudinal command from iLQR and its lateral command from LQR.

use super::{IlqrTracker, LqrTracker, TrackError, Tracker};
use crate::dynamics::Command;
use crate::state::EgoState;
use crate::trajectory::Trajectory;

/// iLQR's acceleration with LQR's steering rate, both solved from the same state and
/// trajectory with nuPlan's default parameters.
///
/// Behind a learned planner the two nuPlan trackers fail in different places: iLQR, which
/// follows the plan's speed profile closely, holds back behind leads and pedestrians where
/// LQR's proportional speed loop does not, while LQR's lateral loop keeps the ego on the
/// road in sharp curves where iLQR's does not (docs/rl-adapter.md). This tracker combines
/// the two halves; nuPlan's LQR decouples them the same way (a longitudinal loop on speed, a
/// lateral loop on lateral and heading error). It costs one iLQR solve and one LQR solve per
/// step.
#[derive(Debug, Clone, Default)]
pub struct SplitTracker {
    /// Gives the acceleration.
    pub longitudinal: IlqrTracker,
    /// Gives the steering rate.
    pub lateral: LqrTracker,
}

impl Tracker for SplitTracker {
    fn track(
        &mut self,
        current_us: i64,
        next_us: i64,
        state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<Command, TrackError> {
        let accel = self
            .longitudinal
            .track(current_us, next_us, state, trajectory)?
            .accel;
        let steering_rate = self
            .lateral
            .track(current_us, next_us, state, trajectory)?
            .steering_rate;
        Ok(Command::new(accel, steering_rate))
    }
}
