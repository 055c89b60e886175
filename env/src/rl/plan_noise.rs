//! Plan noise: one plan's draw of errors ([`PlanErrors`]) and how it moves the plan's
//! future, from clipped normal draws.

use crate::geometry::wrap_angle;
use crate::state::EgoState;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One plan's draw of [`PlanNoise`](super::PlanNoise).
#[derive(Debug, Clone, Copy)]
pub(super) struct PlanErrors {
    /// Shift along the pivot's heading [m].
    pub(super) longitudinal: f64,
    /// Sideways shift [m].
    pub(super) lateral: f64,
    /// Rotation of the path [rad].
    pub(super) rotation: f64,
    /// Error of the headings alone [rad].
    pub(super) heading: f64,
    /// Relative distance error.
    pub(super) speed: f64,
}

impl PlanErrors {
    /// Moves the states after `now`: turned by `rotation` about the plan's pose at `now` (its
    /// last state at or before `now`), their distances from it scaled by `1 + speed`
    /// (speeds and accelerations too), shifted `longitudinal` ahead and `lateral` to the
    /// left of it; their headings turn by `rotation + heading`.
    pub(super) fn apply(&self, states: &mut [EgoState], now: i64) {
        let pivot_at = states.iter().rposition(|s| s.time_us <= now).unwrap_or(0);
        let pivot = states[pivot_at];
        let (s0, c0) = pivot.heading.sin_cos();
        let (sr, cr) = self.rotation.sin_cos();
        let scale = 1.0 + self.speed;
        let shift_x = c0 * self.longitudinal - s0 * self.lateral;
        let shift_y = s0 * self.longitudinal + c0 * self.lateral;
        for s in states.iter_mut().filter(|s| s.time_us > pivot.time_us) {
            let (dx, dy) = (s.x - pivot.x, s.y - pivot.y);
            s.x = pivot.x + scale * (cr * dx - sr * dy) + shift_x;
            s.y = pivot.y + scale * (sr * dx + cr * dy) + shift_y;
            s.heading = wrap_angle(s.heading + self.rotation + self.heading);
            s.vx *= scale;
            s.vy *= scale;
            s.ax *= scale;
            s.ay *= scale;
        }
    }
}

/// A normal draw of standard deviation `sigma` (Box-Muller), clipped to three of them.
pub(super) fn clipped_normal(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
    sigma * z.clamp(-3.0, 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn plan_errors_turn_scale_and_shift_the_future_about_the_current_pose() {
        // a plan along +x at 10 m/s from x = 5, made at t = 0.1 s, with one past state
        let mut states: Vec<EgoState> = (0..=4)
            .map(|i| EgoState {
                time_us: i * 100_000,
                x: 4.0 + i as f64,
                vx: 10.0,
                ax: 1.0,
                ..EgoState::default()
            })
            .collect();
        let before = states.clone();
        let errors = PlanErrors {
            longitudinal: 0.2,
            lateral: 0.3,
            rotation: std::f64::consts::FRAC_PI_2,
            heading: 0.1,
            speed: 0.5,
        };
        errors.apply(&mut states, 100_000);
        // the past and the current pose stay
        assert_eq!(&states[..2], &before[..2]);
        // 1, 2 and 3 m ahead: turned a quarter left (to +y), 1.5, 3 and 4.5 m away, then
        // 0.2 m along and 0.3 m to the left of the pivot's heading (+x, +y)
        for (k, ahead) in [(2, 1.0), (3, 2.0), (4, 3.0)] {
            let s = &states[k];
            assert!((s.x - 5.2).abs() < 1e-12, "{s:?}");
            assert!((s.y - (1.5 * ahead + 0.3)).abs() < 1e-12, "{s:?}");
            assert!((s.heading - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
            assert_eq!((s.vx, s.ax, s.time_us), (15.0, 1.5, before[k].time_us));
        }
    }

    #[test]
    fn clipped_normal_draws_have_the_asked_spread() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<f64> = (0..20_000).map(|_| clipped_normal(&mut rng, 0.2)).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let std =
            (draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / draws.len() as f64).sqrt();
        // a normal clipped at 3 sigma keeps 98.7 % of its standard deviation
        assert!(mean.abs() < 0.006, "{mean}");
        assert!((std - 0.2 * 0.9866).abs() < 0.004, "{std}");
        assert!(draws.iter().all(|d| d.abs() <= 0.6 + 1e-12));
        assert_eq!(clipped_normal(&mut rng, 0.0), 0.0);
    }
}
