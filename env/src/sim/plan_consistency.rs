//! How much consecutive plans of a run disagree about the same future time: the jitter a
//! tracker sees from a learned planner (zero for log replay, whose plans are one log).
//!
//! For the plans made at iterations k and k + 1 and a look-ahead `tau`, the newer plan's
//! pose at `t_{k+1} + tau` is compared with the older plan's pose at the same time, in the
//! older pose's frame: the longitudinal and lateral parts of the position difference and
//! the heading difference.

use super::SimulationHistory;
use crate::geometry::wrap_angle;
use serde::{Deserialize, Serialize};

/// The look-ahead times of the report [s]: the pose perfect tracking executes next, then
/// 0.5, 1, 2 and 4 s ahead.
pub const LOOKAHEADS_S: [f64; 5] = [0.1, 0.5, 1.0, 2.0, 4.0];

/// Sums of squared disagreements between consecutive plans at each of [`LOOKAHEADS_S`],
/// mergeable over scenarios (and stored per scenario by sharded runs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanConsistency {
    /// Per look-ahead: sum of squared longitudinal, lateral and heading differences.
    sums: [[f64; 3]; LOOKAHEADS_S.len()],
    /// Per look-ahead: the number of plan pairs that covered the time.
    counts: [usize; LOOKAHEADS_S.len()],
}

/// The root-mean-square disagreement at one look-ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Disagreement {
    /// The look-ahead [s].
    pub lookahead_s: f64,
    /// RMS along the older plan's heading [m].
    pub longitudinal_m: f64,
    /// RMS across it [m].
    pub lateral_m: f64,
    /// RMS heading difference [rad].
    pub heading_rad: f64,
    /// Plan pairs measured.
    pub pairs: usize,
}

impl PlanConsistency {
    /// The disagreements of the consecutive plans of `history`.
    pub fn of_run(history: &SimulationHistory) -> Self {
        let mut c = Self::default();
        for pair in history.plans.windows(2) {
            let (old, new) = (&pair[0], &pair[1]);
            let made = new.start_us();
            for (j, &tau) in LOOKAHEADS_S.iter().enumerate() {
                let t = made + (tau * 1e6).round() as i64;
                let (Ok(a), Ok(b)) = (old.pose_at(t), new.pose_at(t)) else {
                    continue;
                };
                let (s, co) = a.heading.sin_cos();
                let (dx, dy) = (b.x - a.x, b.y - a.y);
                let lon = co * dx + s * dy;
                let lat = -s * dx + co * dy;
                let dh = wrap_angle(b.heading - a.heading);
                for (sum, d) in c.sums[j].iter_mut().zip([lon, lat, dh]) {
                    *sum += d * d;
                }
                c.counts[j] += 1;
            }
        }
        c
    }

    /// Adds `other`'s pairs to these.
    pub fn merge(&mut self, other: &Self) {
        for j in 0..LOOKAHEADS_S.len() {
            for k in 0..3 {
                self.sums[j][k] += other.sums[j][k];
            }
            self.counts[j] += other.counts[j];
        }
    }

    /// The RMS disagreement at each look-ahead that some pair covered.
    pub fn report(&self) -> Vec<Disagreement> {
        LOOKAHEADS_S
            .iter()
            .zip(self.sums.iter().zip(self.counts))
            .filter(|(_, (_, n))| *n > 0)
            .map(|(&lookahead_s, (s, n))| {
                let rms = |k: usize| (s[k] / n as f64).sqrt();
                Disagreement {
                    lookahead_s,
                    longitudinal_m: rms(0),
                    lateral_m: rms(1),
                    heading_rad: rms(2),
                    pairs: n,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::EgoState;
    use crate::trajectory::Trajectory;

    /// A straight plan along +x at `v` from `t0` [us], shifted sideways by `y` and turned by
    /// `heading`.
    fn plan(t0: i64, x0: f64, v: f64, y: f64, heading: f64) -> Trajectory {
        Trajectory::new(
            (0..=80)
                .map(|i| EgoState {
                    time_us: t0 + i * 100_000,
                    x: x0 + v * 0.1 * i as f64,
                    y,
                    heading,
                    vx: v,
                    ..EgoState::default()
                })
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn consecutive_plans_of_one_path_agree() {
        let history = SimulationHistory {
            plans: (0..5)
                .map(|k| plan(k * 100_000, k as f64, 10.0, 0.0, 0.0))
                .collect(),
            ..SimulationHistory::default()
        };
        let report = PlanConsistency::of_run(&history).report();
        assert_eq!(report.len(), LOOKAHEADS_S.len());
        for d in &report {
            assert_eq!(d.pairs, 4);
            assert!(d.longitudinal_m.abs() < 1e-9 && d.lateral_m < 1e-9 && d.heading_rad < 1e-12);
        }
    }

    #[test]
    fn shifts_and_turns_are_read_in_the_older_plans_frame() {
        // plan 1 is plan 0 moved 0.3 m left, 0.2 m ahead, turned by 0.05 rad
        let history = SimulationHistory {
            plans: vec![
                plan(0, 0.0, 10.0, 0.0, 0.0),
                plan(100_000, 1.2, 10.0, 0.3, 0.05),
            ],
            ..SimulationHistory::default()
        };
        let report = PlanConsistency::of_run(&history).report();
        // the 4 s look-ahead is 4.1 s into plan 0: covered
        assert_eq!(report.len(), LOOKAHEADS_S.len());
        for d in &report {
            assert_eq!(d.pairs, 1);
            assert!((d.longitudinal_m - 0.2).abs() < 1e-9, "{d:?}");
            assert!((d.lateral_m - 0.3).abs() < 1e-9, "{d:?}");
            assert!((d.heading_rad - 0.05).abs() < 1e-12, "{d:?}");
        }
        // merging two runs averages their squares: sqrt((0.3^2 + 0) / 2)
        let mut merged = PlanConsistency::of_run(&history);
        merged.merge(&PlanConsistency::of_run(&SimulationHistory {
            plans: vec![
                plan(0, 0.0, 10.0, 0.0, 0.0),
                plan(100_000, 1.0, 10.0, 0.0, 0.0),
            ],
            ..SimulationHistory::default()
        }));
        let d = merged.report()[0];
        assert_eq!(d.pairs, 2);
        assert!((d.lateral_m - (0.09f64 / 2.0).sqrt()).abs() < 1e-9);
    }
}
