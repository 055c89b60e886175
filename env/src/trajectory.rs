//! Timed ego trajectories, interpolated as nuPlan's `InterpolatedTrajectory` does.
//!
//! Linear quantities (position, velocities, accelerations, steering angle) are interpolated
//! linearly in time with scipy's `interp1d` formula (searchsorted-left bracket, clipped to
//! the ends); the heading is unwrapped over the whole trajectory once, interpolated, and
//! wrapped back to `[-pi, pi)`. Interpolated states carry zero yaw rate, yaw acceleration and
//! steering rate, like nuPlan's states rebuilt from a split state.

use crate::geometry::{unwrap_angles, wrap_angle, Pose};
use crate::state::{us_to_s, EgoState};
use thiserror::Error;

/// Why a trajectory could not be built or queried.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// Fewer than two states.
    #[error("a trajectory needs at least 2 states, got {0}")]
    TooShort(usize),
    /// Time stamps do not strictly increase.
    #[error("trajectory timestamps must strictly increase: state {index} has t = {time_s} s, not after the previous {prev_s} s")]
    NonIncreasing {
        /// Index of the offending state.
        index: usize,
        /// Its time [s].
        time_s: f64,
        /// The previous state's time [s].
        prev_s: f64,
    },
    /// A state holds NaN or an infinity.
    #[error("trajectory state {index} has a non-finite value (NaN or infinity)")]
    NonFinite {
        /// Index of the offending state.
        index: usize,
    },
    /// A query outside the covered time span.
    #[error("time {time_s} s is outside the trajectory, which covers [{start_s}, {end_s}] s")]
    OutOfRange {
        /// The queried time [s].
        time_s: f64,
        /// First time covered [s].
        start_s: f64,
        /// Last time covered [s].
        end_s: f64,
    },
}

/// A timed sequence of ego states (rear axle), at least two, strictly increasing in time.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    states: Vec<EgoState>,
    times: Vec<f64>,
    unwrapped_heading: Vec<f64>,
    revision: u64,
}

/// Source of trajectory revisions: every (re)built trajectory gets a new one.
static REVISIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

impl Trajectory {
    /// Builds a trajectory, validating it (>= 2 states, increasing times, finite values).
    pub fn new(states: Vec<EgoState>) -> Result<Self, TrajectoryError> {
        let mut t = Self {
            states,
            ..Self::default()
        };
        t.rebuild()?;
        Ok(t)
    }

    /// Replaces the states with `states`, reusing this trajectory's buffers (no allocation
    /// once the buffers are large enough). On error the trajectory is left empty.
    pub fn assign(&mut self, states: &[EgoState]) -> Result<(), TrajectoryError> {
        self.states.clear();
        self.states.extend_from_slice(states);
        self.rebuild()
    }

    fn rebuild(&mut self) -> Result<(), TrajectoryError> {
        self.revision = REVISIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.times.clear();
        self.unwrapped_heading.clear();
        let result = self.validate();
        if result.is_err() {
            self.states.clear();
            return result;
        }
        self.times
            .extend(self.states.iter().map(|s| s.time_us as f64));
        self.unwrapped_heading
            .extend(self.states.iter().map(|s| s.heading));
        unwrap_angles(&mut self.unwrapped_heading);
        Ok(())
    }

    fn validate(&self) -> Result<(), TrajectoryError> {
        if self.states.len() < 2 {
            return Err(TrajectoryError::TooShort(self.states.len()));
        }
        for (i, s) in self.states.iter().enumerate() {
            if !s.is_finite() {
                return Err(TrajectoryError::NonFinite { index: i });
            }
            if i > 0 && s.time_us <= self.states[i - 1].time_us {
                return Err(TrajectoryError::NonIncreasing {
                    index: i,
                    time_s: s.time_s(),
                    prev_s: self.states[i - 1].time_s(),
                });
            }
        }
        Ok(())
    }

    /// An identifier of this trajectory's content: changes whenever the states are
    /// replaced, kept by clones. Trackers use it to reuse work done for the same trajectory.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The states as given.
    pub fn states(&self) -> &[EgoState] {
        &self.states
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// True if the trajectory holds no state (only after a failed [`Trajectory::assign`]).
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// First time covered [us].
    pub fn start_us(&self) -> i64 {
        self.states.first().map_or(0, |s| s.time_us)
    }

    /// Last time covered [us].
    pub fn end_us(&self) -> i64 {
        self.states.last().map_or(0, |s| s.time_us)
    }

    /// Checks that `time_us` lies within the trajectory.
    pub fn check_covers(&self, time_us: i64) -> Result<(), TrajectoryError> {
        if self.states.is_empty() || time_us < self.start_us() || time_us > self.end_us() {
            return Err(TrajectoryError::OutOfRange {
                time_s: us_to_s(time_us),
                start_s: us_to_s(self.start_us()),
                end_s: us_to_s(self.end_us()),
            });
        }
        Ok(())
    }

    /// Bracket (lo, hi) and the interpolation parameter of `time_us` (scipy interp1d rule).
    #[inline]
    fn bracket(&self, time_us: i64) -> (usize, usize, f64) {
        let x = time_us as f64;
        let n = self.times.len();
        let idx = self.times.partition_point(|&t| t < x).clamp(1, n - 1);
        (idx - 1, idx, x)
    }

    #[inline]
    fn lerp(&self, lo: usize, hi: usize, x: f64, y_lo: f64, y_hi: f64) -> f64 {
        let slope = (y_hi - y_lo) / (self.times[hi] - self.times[lo]);
        slope * (x - self.times[lo]) + y_lo
    }

    /// The interpolated rear-axle pose at `time_us`.
    pub fn pose_at(&self, time_us: i64) -> Result<Pose, TrajectoryError> {
        self.check_covers(time_us)?;
        let (lo, hi, x) = self.bracket(time_us);
        let (a, b) = (&self.states[lo], &self.states[hi]);
        Ok(Pose::new(
            self.lerp(lo, hi, x, a.x, b.x),
            self.lerp(lo, hi, x, a.y, b.y),
            wrap_angle(self.lerp(
                lo,
                hi,
                x,
                self.unwrapped_heading[lo],
                self.unwrapped_heading[hi],
            )),
        ))
    }

    /// The interpolated state at `time_us` (yaw rate, yaw acceleration and steering rate 0).
    pub fn state_at(&self, time_us: i64) -> Result<EgoState, TrajectoryError> {
        let pose = self.pose_at(time_us)?;
        let (lo, hi, x) = self.bracket(time_us);
        let (a, b) = (&self.states[lo], &self.states[hi]);
        let time = self.lerp(lo, hi, x, a.time_us as f64, b.time_us as f64);
        Ok(EgoState {
            time_us: time as i64,
            x: pose.x,
            y: pose.y,
            heading: pose.heading,
            vx: self.lerp(lo, hi, x, a.vx, b.vx),
            vy: self.lerp(lo, hi, x, a.vy, b.vy),
            ax: self.lerp(lo, hi, x, a.ax, b.ax),
            ay: self.lerp(lo, hi, x, a.ay, b.ay),
            steering_angle: self.lerp(lo, hi, x, a.steering_angle, b.steering_angle),
            steering_rate: 0.0,
            yaw_rate: 0.0,
            yaw_accel: 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn st(t_us: i64, x: f64, heading: f64, vx: f64) -> EgoState {
        EgoState {
            time_us: t_us,
            x,
            heading,
            vx,
            ..Default::default()
        }
    }

    #[test]
    fn interpolates_linearly_and_hits_samples() {
        let t = Trajectory::new(vec![st(0, 0.0, 0.0, 1.0), st(100_000, 1.0, 0.1, 3.0)]).unwrap();
        let m = t.state_at(50_000).unwrap();
        assert!((m.x - 0.5).abs() < 1e-15 && (m.vx - 2.0).abs() < 1e-15);
        assert!((m.heading - 0.05).abs() < 1e-15);
        assert_eq!(m.time_us, 50_000);
        assert_eq!(t.state_at(0).unwrap().x, 0.0);
        assert_eq!(t.state_at(100_000).unwrap().x, 1.0);
    }

    #[test]
    fn heading_interpolates_across_the_wrap() {
        let t = Trajectory::new(vec![
            st(0, 0.0, PI - 0.1, 1.0),
            st(100_000, 1.0, -PI + 0.1, 1.0),
        ])
        .unwrap();
        let h = t.pose_at(50_000).unwrap().heading;
        assert!((h.abs() - PI).abs() < 1e-12, "{h}");
        let q = t.pose_at(25_000).unwrap().heading;
        assert!((q - (PI - 0.05)).abs() < 1e-12, "{q}");
    }

    #[test]
    fn rejects_bad_trajectories() {
        assert_eq!(
            Trajectory::new(vec![st(0, 0.0, 0.0, 0.0)]).unwrap_err(),
            TrajectoryError::TooShort(1)
        );
        assert!(matches!(
            Trajectory::new(vec![st(0, 0.0, 0.0, 0.0), st(0, 1.0, 0.0, 0.0)]),
            Err(TrajectoryError::NonIncreasing { index: 1, .. })
        ));
        assert!(matches!(
            Trajectory::new(vec![st(0, 0.0, 0.0, 0.0), st(10, f64::NAN, 0.0, 0.0)]),
            Err(TrajectoryError::NonFinite { index: 1 })
        ));
        let t = Trajectory::new(vec![st(0, 0.0, 0.0, 0.0), st(10, 1.0, 0.0, 0.0)]).unwrap();
        assert!(matches!(
            t.state_at(11),
            Err(TrajectoryError::OutOfRange { .. })
        ));
        assert!(matches!(
            t.state_at(-1),
            Err(TrajectoryError::OutOfRange { .. })
        ));
    }

    proptest! {
        #[test]
        fn interpolation_stays_between_neighbours(xs in proptest::collection::vec(-50.0f64..50.0, 2..20), frac in 0.0f64..1.0) {
            let states: Vec<_> = xs.iter().enumerate().map(|(i, &x)| st(i as i64 * 100_000, x, 0.0, 0.0)).collect();
            let t = Trajectory::new(states).unwrap();
            let q = (frac * t.end_us() as f64) as i64;
            let x = t.state_at(q).unwrap().x;
            let i = ((q / 100_000) as usize).min(xs.len() - 2);
            let (lo, hi) = (xs[i].min(xs[i + 1]), xs[i].max(xs[i + 1]));
            prop_assert!(x >= lo - 1e-9 && x <= hi + 1e-9);
        }
    }
}
