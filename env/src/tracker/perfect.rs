//! nuPlan's perfect tracking: no tracker and no vehicle model, the ego is placed on the plan.

use super::{Controller, TrackError};
use crate::state::EgoState;
use crate::trajectory::Trajectory;

/// nuPlan's perfect tracking: the next state is the trajectory interpolated at the next time.
#[derive(Debug, Clone, Copy, Default)]
pub struct PerfectTracking;

impl Controller for PerfectTracking {
    fn reset(&mut self, _state: &EgoState) {}

    fn step(
        &mut self,
        _current_us: i64,
        next_us: i64,
        _state: &EgoState,
        trajectory: &Trajectory,
    ) -> Result<EgoState, TrackError> {
        let next = trajectory.state_at(next_us)?;
        if next.speed() >= 50.0 {
            return Err(TrackError::TooFast {
                speed: next.speed(),
                time_s: next.time_s(),
            });
        }
        Ok(next)
    }
}
