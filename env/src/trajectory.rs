//! Timed ego trajectories, interpolated as nuPlan's `InterpolatedTrajectory` does.
//!
//! Linear quantities (position, velocities, accelerations, steering angle) are interpolated
//! linearly in time with scipy's `interp1d` formula (searchsorted-left bracket, clipped to
//! the ends); the heading is unwrapped over the whole trajectory once, interpolated, and
//! wrapped back to `[-pi, pi)`. Interpolated states carry zero yaw rate, yaw acceleration and
//! steering rate, like nuPlan's states rebuilt from a split state.

mod window;

pub(crate) use window::{LogSamples, LogWindow, PlanView};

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

/// Source of thread ids for revisions (a thread takes one the first time it builds a
/// trajectory).
static REVISION_THREADS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

thread_local! {
    /// This thread's next revision: its id in the high 24 bits, a counter below, so that
    /// revisions are unique across threads without a shared counter on the hot path.
    static NEXT_REVISION: std::cell::Cell<u64> = std::cell::Cell::new(
        REVISION_THREADS.fetch_add(1, std::sync::atomic::Ordering::Relaxed) << 40,
    );
}

/// A revision never handed out before.
fn next_revision() -> u64 {
    NEXT_REVISION.with(|r| {
        let v = r.get() + 1;
        r.set(v);
        v
    })
}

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
        self.revision = next_revision();
        self.times.clear();
        self.unwrapped_heading.clear();
        // one pass: validate while filling the caches (the error path re-validates for the
        // message of the first bad state)
        let mut ok = self.states.len() >= 2;
        let mut prev = i64::MIN;
        for s in &self.states {
            ok &= s.is_finite() && s.time_us > prev;
            prev = s.time_us;
            self.times.push(s.time_us as f64);
            self.unwrapped_heading.push(s.heading);
        }
        if !ok {
            let result = self.validate();
            self.states.clear();
            self.times.clear();
            self.unwrapped_heading.clear();
            return result;
        }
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

    /// Reserves room for `states` states, so that assigning that many allocates nothing.
    pub fn reserve(&mut self, states: usize) {
        self.states.reserve(states);
        self.times.reserve(states);
        self.unwrapped_heading.reserve(states);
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
        check_covers(
            !self.states.is_empty(),
            self.start_us(),
            self.end_us(),
            time_us,
        )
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
        lerp((self.times[lo], self.times[hi]), x, y_lo, y_hi)
    }

    /// The interpolated rear-axle pose at `time_us`.
    pub fn pose_at(&self, time_us: i64) -> Result<Pose, TrajectoryError> {
        self.check_covers(time_us)?;
        let (lo, hi, x) = self.bracket(time_us);
        Ok(self.pose_in(lo, hi, x))
    }

    /// The pose interpolated in the bracket `(lo, hi)` at `x` (us as f64).
    #[inline]
    fn pose_in(&self, lo: usize, hi: usize, x: f64) -> Pose {
        let (a, b) = (&self.states[lo], &self.states[hi]);
        interpolate_pose(
            [a.x, a.y],
            [b.x, b.y],
            (self.times[lo], self.times[hi]),
            (self.unwrapped_heading[lo], self.unwrapped_heading[hi]),
            x,
        )
    }

    /// Samples the pose and longitudinal speed at increasing times: call
    /// [`Sampler::pose_and_speed`] with non-decreasing times (each bracket search starts
    /// where the last one ended; the results equal [`Trajectory::state_at`]'s).
    pub fn sampler(&self) -> Sampler<'_> {
        Sampler {
            trajectory: self,
            cursor: 1,
        }
    }

    /// The interpolated state at `time_us` (yaw rate, yaw acceleration and steering rate 0).
    pub fn state_at(&self, time_us: i64) -> Result<EgoState, TrajectoryError> {
        self.check_covers(time_us)?;
        let (lo, hi, x) = self.bracket(time_us);
        let pose = self.pose_in(lo, hi, x);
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

/// Checks that `time_us` lies in `[start_us, end_us]` of a trajectory (`nonempty` false: none).
fn check_covers(
    nonempty: bool,
    start_us: i64,
    end_us: i64,
    time_us: i64,
) -> Result<(), TrajectoryError> {
    if !nonempty || time_us < start_us || time_us > end_us {
        return Err(TrajectoryError::OutOfRange {
            time_s: us_to_s(time_us),
            start_s: us_to_s(start_us),
            end_s: us_to_s(end_us),
        });
    }
    Ok(())
}

/// scipy's `interp1d` between `y_lo` at `t.0` and `y_hi` at `t.1`, at `x`.
#[inline]
fn lerp(t: (f64, f64), x: f64, y_lo: f64, y_hi: f64) -> f64 {
    let slope = (y_hi - y_lo) / (t.1 - t.0);
    slope * (x - t.0) + y_lo
}

/// The rear-axle pose at `x` between positions `a` and `b` at times `t` with unwrapped
/// headings `h`: position and heading interpolated linearly, the heading wrapped back.
#[inline]
fn interpolate_pose(a: [f64; 2], b: [f64; 2], t: (f64, f64), h: (f64, f64), x: f64) -> Pose {
    Pose::new(
        lerp(t, x, a[0], b[0]),
        lerp(t, x, a[1], b[1]),
        wrap_angle(lerp(t, x, h.0, h.1)),
    )
}

/// A cursor over a trajectory for queries at non-decreasing times (see
/// [`Trajectory::sampler`]).
#[derive(Debug, Clone)]
pub struct Sampler<'a> {
    trajectory: &'a Trajectory,
    cursor: usize,
}

impl Sampler<'_> {
    /// The pose and longitudinal speed at `time_us`, which must not precede the previous
    /// query's time (checked in debug builds).
    pub fn pose_and_speed(&mut self, time_us: i64) -> Result<(Pose, f64), TrajectoryError> {
        let t = self.trajectory;
        t.check_covers(time_us)?;
        let x = time_us as f64;
        let n = t.times.len();
        debug_assert!(self.cursor <= 1 || t.times[self.cursor - 1] < x || self.cursor == n - 1);
        // the first index with times[i] >= x, clamped to [1, n - 1] (as `bracket`)
        while self.cursor < n - 1 && t.times[self.cursor] < x {
            self.cursor += 1;
        }
        let (lo, hi) = (self.cursor - 1, self.cursor);
        let pose = t.pose_in(lo, hi, x);
        let (a, b) = (&t.states[lo], &t.states[hi]);
        Ok((pose, t.lerp(lo, hi, x, a.vx, b.vx)))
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

    #[test]
    fn sampler_equals_state_at() {
        let states: Vec<EgoState> = (0..30)
            .map(|k| {
                let mut s = st(
                    k * 100_000 + (k % 3) * 7,
                    0.3 * (k * k) as f64,
                    3.0 - 0.25 * k as f64,
                    1.0 + 0.1 * k as f64,
                );
                s.y = (k as f64 * 0.4).sin();
                s
            })
            .collect();
        let t = Trajectory::new(states).unwrap();
        let mut sampler = t.sampler();
        for q in (0..=2_900_000).step_by(33_333).chain([2_900_007]) {
            let (pose, v) = sampler.pose_and_speed(q).unwrap();
            let s = t.state_at(q).unwrap();
            assert_eq!(
                (pose.x, pose.y, pose.heading, v),
                (s.x, s.y, s.heading, s.vx),
                "t = {q}"
            );
        }
        assert!(sampler.pose_and_speed(3_000_000).is_err());
    }
}
