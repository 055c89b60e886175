//! Plans that are windows of a log, sampled in place.
//!
//! The log-replay planner's plan is the window of the ego log from the current frame to 8 s
//! ahead. Rather than copying it into a [`Trajectory`] at every step, [`LogSamples`]
//! arranges the log once (the values a query reads, compactly; where the heading wraps;
//! where the log is no valid trajectory), and a [`LogWindow`] is then just a range of it:
//! setting it reads nothing, a query reads the two samples around its time. Every value
//! equals, bit for bit, what a `Trajectory` of the window's states gives: the same
//! bracket, the same interpolation, the heading unwrapped over the window as
//! [`unwrap_angles`] does (from the jumps within the window).
//!
//! [`unwrap_angles`]: crate::geometry::unwrap_angles

use super::{check_covers, interpolate_pose, lerp, Sampler, Trajectory, TrajectoryError};
use crate::geometry::{unwrap_jump, Pose};
use crate::state::EgoState;
use std::ops::Range;

/// What a query reads of a log state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    time_us: i64,
    x: f64,
    y: f64,
    heading: f64,
    vx: f64,
}

impl Sample {
    /// The state's time [us].
    pub(crate) fn time_us(&self) -> i64 {
        self.time_us
    }
}

/// A heading jump of more than pi between a log state and its predecessor: the step that
/// unwrapping adds to its correction from that state on.
#[derive(Debug, Clone, Copy)]
struct Jump {
    index: usize,
    correction: f64,
}

/// An ego log arranged for windows of it to be sampled in place (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct LogSamples {
    samples: Vec<Sample>,
    /// The heading jumps, by increasing index.
    jumps: Vec<Jump>,
    /// States that no trajectory may hold, increasing: not finite, or at the earliest
    /// time (`Trajectory` checks each time against the previous one's, the first one's
    /// against `i64::MIN`).
    invalid: Vec<usize>,
    /// States not after their predecessor, increasing.
    unordered: Vec<usize>,
}

impl LogSamples {
    /// The arrangement of `log`.
    pub(crate) fn new(log: &[EgoState]) -> Self {
        let mut jumps = Vec::new();
        let mut unordered = Vec::new();
        for (i, w) in log.windows(2).enumerate() {
            if let Some(correction) = unwrap_jump(w[0].heading, w[1].heading) {
                jumps.push(Jump {
                    index: i + 1,
                    correction,
                });
            }
            if w[1].time_us <= w[0].time_us {
                unordered.push(i + 1);
            }
        }
        Self {
            samples: log
                .iter()
                .map(|s| Sample {
                    time_us: s.time_us,
                    x: s.x,
                    y: s.y,
                    heading: s.heading,
                    vx: s.vx,
                })
                .collect(),
            jumps,
            invalid: (0..log.len())
                .filter(|&i| !log[i].is_finite() || log[i].time_us == i64::MIN)
                .collect(),
            unordered,
        }
    }

    /// Number of states.
    pub(crate) fn len(&self) -> usize {
        self.samples.len()
    }

    /// Time of state `i` [us].
    pub(crate) fn time_us(&self, i: usize) -> i64 {
        self.samples[i].time_us
    }

    /// The samples, one per state.
    pub(crate) fn samples(&self) -> &[Sample] {
        &self.samples
    }
}

/// Whether a sorted list holds a value in `range`.
fn holds_any(sorted: &[usize], range: Range<usize>) -> bool {
    let i = sorted.partition_point(|&v| v < range.start);
    sorted.get(i).is_some_and(|&v| v < range.end)
}

/// A window `[start, end)` of a [`LogSamples`] as a trajectory (see the module docs).
#[derive(Debug, Clone, Default)]
pub(crate) struct LogWindow {
    range: Range<usize>,
    /// The log's jumps within the window (indices in `(start, end)`).
    jumps: Range<usize>,
}

impl LogWindow {
    /// Makes the window `range` of `log` if `log`'s states there form a valid trajectory
    /// (as [`Trajectory::assign`] checks it); false otherwise (the window is unchanged).
    pub(crate) fn set(&mut self, log: &LogSamples, range: Range<usize>) -> bool {
        let valid = range.len() >= 2
            && range.end <= log.len()
            && !holds_any(&log.invalid, range.clone())
            && !holds_any(&log.unordered, range.start + 1..range.end);
        if valid {
            let from = log.jumps.partition_point(|j| j.index <= range.start);
            let to = log.jumps.partition_point(|j| j.index < range.end);
            *self = Self {
                range,
                jumps: from..to,
            };
        }
        valid
    }

    /// The log's states this window covers.
    pub(crate) fn range(&self) -> Range<usize> {
        self.range.clone()
    }

    /// The window over `log` (the log of the last [`LogWindow::set`]).
    pub(crate) fn view<'a>(&self, log: &'a LogSamples) -> WindowView<'a> {
        WindowView {
            samples: &log.samples[self.range.clone()],
            first: self.range.start,
            jumps: &log.jumps[self.jumps.clone()],
        }
    }
}

/// A [`LogWindow`] with its log: the queries of a trajectory.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WindowView<'a> {
    samples: &'a [Sample],
    /// Index of `samples[0]` in the log.
    first: usize,
    /// The jumps within the window.
    jumps: &'a [Jump],
}

impl WindowView<'_> {
    #[inline]
    fn time(&self, i: usize) -> f64 {
        self.samples[i].time_us as f64
    }

    fn start_us(&self) -> i64 {
        self.samples[0].time_us
    }

    fn end_us(&self) -> i64 {
        self.samples[self.samples.len() - 1].time_us
    }

    /// The heading of state `i` unwrapped over the window (as `unwrap_angles` over the
    /// window's headings).
    #[inline]
    fn heading(&self, i: usize) -> f64 {
        let raw = self.samples[i].heading;
        if i == 0 {
            return raw;
        }
        let mut correction = 0.0;
        for j in self.jumps {
            if j.index > self.first + i {
                break;
            }
            correction += j.correction;
        }
        raw + correction
    }

    /// Bracket (lo, hi) of a covered `time_us` by the scipy `interp1d` rule, as
    /// [`Trajectory`]'s search finds it: the first state at or after the time, clamped to
    /// `[1, n - 1]`; the search starts where evenly spaced states put the time.
    #[inline]
    fn bracket(&self, time_us: i64) -> (usize, usize, f64) {
        let x = time_us as f64;
        let n = self.samples.len();
        let t0 = self.samples[0].time_us;
        let step = (self.samples[1].time_us - t0) as u64;
        let guess = ((time_us - t0).max(0) as u64).div_ceil(step);
        let mut i = usize::try_from(guess).unwrap_or(n).min(n);
        while i > 0 && self.time(i - 1) >= x {
            i -= 1;
        }
        while i < n && self.time(i) < x {
            i += 1;
        }
        let hi = i.clamp(1, n - 1);
        (hi - 1, hi, x)
    }

    /// The pose and longitudinal speed at `time_us`.
    fn pose_and_speed(&self, time_us: i64) -> Result<(Pose, f64), TrajectoryError> {
        check_covers(true, self.start_us(), self.end_us(), time_us)?;
        let (lo, hi, x) = self.bracket(time_us);
        let (a, b) = (&self.samples[lo], &self.samples[hi]);
        let t = (self.time(lo), self.time(hi));
        let h = (self.heading(lo), self.heading(hi));
        let pose = interpolate_pose([a.x, a.y], [b.x, b.y], t, h, x);
        Ok((pose, lerp(t, x, a.vx, b.vx)))
    }
}

/// A plan as the environment samples it: a trajectory, or a window of the ego log.
#[derive(Debug, Clone, Copy)]
pub(crate) enum PlanView<'a> {
    /// A planner's trajectory.
    Trajectory(&'a Trajectory),
    /// A log-replay plan, in place.
    Window(WindowView<'a>),
}

impl<'a> PlanView<'a> {
    /// First time covered [us].
    pub(crate) fn start_us(&self) -> i64 {
        match self {
            Self::Trajectory(t) => t.start_us(),
            Self::Window(w) => w.start_us(),
        }
    }

    /// Last time covered [us].
    pub(crate) fn end_us(&self) -> i64 {
        match self {
            Self::Trajectory(t) => t.end_us(),
            Self::Window(w) => w.end_us(),
        }
    }

    /// Checks that `time_us` lies within the plan.
    pub(crate) fn check_covers(&self, time_us: i64) -> Result<(), TrajectoryError> {
        match self {
            Self::Trajectory(t) => t.check_covers(time_us),
            Self::Window(w) => check_covers(true, w.start_us(), w.end_us(), time_us),
        }
    }

    /// The interpolated rear-axle pose at `time_us`.
    pub(crate) fn pose_at(&self, time_us: i64) -> Result<Pose, TrajectoryError> {
        match self {
            Self::Trajectory(t) => t.pose_at(time_us),
            Self::Window(w) => w.pose_and_speed(time_us).map(|(p, _)| p),
        }
    }

    /// A cursor for queries at non-decreasing times (see [`Trajectory::sampler`]).
    pub(crate) fn sampler(&self) -> PlanSampler<'a> {
        match *self {
            Self::Trajectory(t) => PlanSampler::Trajectory(t.sampler()),
            Self::Window(w) => PlanSampler::Window(w),
        }
    }
}

/// A cursor over a [`PlanView`] (see [`Sampler`]).
#[derive(Debug, Clone)]
pub(crate) enum PlanSampler<'a> {
    /// Over a trajectory.
    Trajectory(Sampler<'a>),
    /// Over a log window (whose queries need no cursor).
    Window(WindowView<'a>),
}

impl PlanSampler<'_> {
    /// The pose and longitudinal speed at `time_us`, which must not precede the previous
    /// query's time.
    pub(crate) fn pose_and_speed(&mut self, time_us: i64) -> Result<(Pose, f64), TrajectoryError> {
        match self {
            Self::Trajectory(s) => s.pose_and_speed(time_us),
            Self::Window(w) => w.pose_and_speed(time_us),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log with uneven steps, wrapping headings, and a stretch that is no trajectory.
    fn log() -> Vec<EgoState> {
        (0..60)
            .map(|k: i64| EgoState {
                time_us: k * 100_000 + (k % 4) * 1_000,
                x: 0.3 * (k * k) as f64,
                y: (k as f64 * 0.4).sin(),
                heading: wrap(2.5 + 0.45 * k as f64),
                vx: 1.0 + 0.1 * k as f64,
                ..EgoState::default()
            })
            .collect()
    }

    fn wrap(a: f64) -> f64 {
        crate::geometry::wrap_angle(a)
    }

    #[test]
    fn windows_sample_as_trajectories_of_their_states() {
        let mut log = log();
        log[41].x = f64::NAN;
        log[50].time_us = log[49].time_us;
        let samples = LogSamples::new(&log);
        let mut window = LogWindow::default();
        for start in 0..log.len() {
            for end in start..=log.len() {
                let trajectory = Trajectory::new(log[start..end].to_vec());
                assert_eq!(
                    window.set(&samples, start..end),
                    trajectory.is_ok(),
                    "{start}..{end}"
                );
                let Ok(trajectory) = trajectory else {
                    continue;
                };
                let plan = PlanView::Window(window.view(&samples));
                let (t0, t1) = (trajectory.start_us(), trajectory.end_us());
                assert_eq!((plan.start_us(), plan.end_us()), (t0, t1));
                let mut sampler = plan.sampler();
                for time in (t0 - 1..=t1 + 1).step_by(23_456).chain([t1, t1 + 1]) {
                    let want = trajectory.state_at(time);
                    assert_eq!(plan.check_covers(time).is_ok(), want.is_ok());
                    let Ok(want) = want else {
                        continue;
                    };
                    let (pose, v) = sampler.pose_and_speed(time).unwrap();
                    assert_eq!(
                        (pose.x, pose.y, pose.heading, v),
                        (want.x, want.y, want.heading, want.vx),
                        "{start}..{end} at {time}"
                    );
                    assert_eq!(plan.pose_at(time).unwrap(), pose);
                }
            }
        }
    }
}
