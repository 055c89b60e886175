//! nuPlan's least-squares fits of a velocity and a curvature profile to a pose sequence
//! (`get_velocity_curvature_profiles_with_derivatives_from_poses`), shared by the LQR and
//! iLQR trackers.
//!
//! nuPlan solves both fits in the space of (initial value, derivatives) with a dense
//! pseudo-inverse. The problems are strictly convex, so their minimiser is unique; gapsim
//! solves the same problems in the space of the profile values themselves, where the normal
//! matrices are banded (penta-diagonal for velocity, tri-diagonal for curvature), with a
//! banded Cholesky factorisation: O(M) instead of O(M^3), same minimiser.
//!
//! With M displacements over steps of `dt`:
//! - velocity: minimise `sum_k |d_k - dt v_k (cos th_k, sin th_k)|^2 + l_j sum ((v_{k+2} - 2 v_{k+1} + v_k) / dt)^2`
//!   (`l_j` the jerk penalty on differences of `a_k = (v_{k+1} - v_k) / dt`);
//! - curvature: minimise `sum_k (dth_k - dt v_k kappa_k)^2 + l_0 kappa_0^2 + l_c sum ((kappa_{k+1} - kappa_k) / dt)^2`.

use crate::geometry::{wrap_angle, Pose};

/// Fitted profiles: `velocity` and `curvature` have one value per displacement (M),
/// `acceleration` and `curvature_rate` one fewer.
#[derive(Debug, Clone, Default)]
pub struct ProfileFit {
    /// Velocity at the start of each displacement [m/s].
    pub velocity: Vec<f64>,
    /// Acceleration between consecutive velocities [m/s^2].
    pub acceleration: Vec<f64>,
    /// Curvature at the start of each displacement [1/m].
    pub curvature: Vec<f64>,
    /// Curvature rate between consecutive curvatures [1/(m s)].
    pub curvature_rate: Vec<f64>,
    band: BandScratch,
}

/// Penalties of the fits (nuPlan: jerk 1e-4, curvature rate 1e-2, initial curvature 1e-10).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitPenalties {
    /// Weight on squared differences of acceleration.
    pub jerk: f64,
    /// Weight on squared curvature rates.
    pub curvature_rate: f64,
    /// Weight on the squared initial curvature (keeps the problem definite at standstill).
    pub initial_curvature: f64,
}

impl Default for FitPenalties {
    fn default() -> Self {
        Self {
            jerk: 1e-4,
            curvature_rate: 1e-2,
            initial_curvature: 1e-10,
        }
    }
}

impl ProfileFit {
    /// Fits both profiles to `poses` sampled every `dt` seconds (at least 2 poses).
    pub fn fit(&mut self, poses: &[Pose], dt: f64, penalties: FitPenalties) {
        let m = poses.len().saturating_sub(1);
        debug_assert!(m >= 1, "need at least two poses");
        self.velocity.clear();
        self.acceleration.clear();
        self.curvature.clear();
        self.curvature_rate.clear();

        // Velocity: H = dt^2 I + (l_j / dt^2) D2' D2, b_k = dt (cos th_k dx_k + sin th_k dy_k).
        let b = &mut self.band;
        b.reset(m);
        let cj = penalties.jerk / (dt * dt);
        for k in 0..m {
            let (s, c) = poses[k].heading.sin_cos();
            let dx = poses[k + 1].x - poses[k].x;
            let dy = poses[k + 1].y - poses[k].y;
            b.diag[k] += dt * dt;
            b.rhs[k] = dt * (c * dx + s * dy);
        }
        for r in 0..m.saturating_sub(2) {
            // w = [1, -2, 1] on (r, r+1, r+2): H += cj w w'.
            b.diag[r] += cj;
            b.diag[r + 1] += 4.0 * cj;
            b.diag[r + 2] += cj;
            b.off1[r + 1] += -2.0 * cj;
            b.off1[r + 2] += -2.0 * cj;
            b.off2[r + 2] += cj;
        }
        b.solve();
        self.velocity.extend_from_slice(&b.rhs[..m]);
        self.acceleration
            .extend(self.velocity.windows(2).map(|w| (w[1] - w[0]) / dt));

        // Curvature: H = diag((v_k dt)^2) + l_0 e0 e0' + (l_c / dt^2) D1' D1, b_k = v_k dt dth_k.
        b.reset(m);
        let cc = penalties.curvature_rate / (dt * dt);
        for k in 0..m {
            let vdt = self.velocity[k] * dt;
            let dth = wrap_angle(poses[k + 1].heading - poses[k].heading);
            b.diag[k] += vdt * vdt;
            b.rhs[k] = vdt * dth;
        }
        b.diag[0] += penalties.initial_curvature;
        for r in 0..m.saturating_sub(1) {
            b.diag[r] += cc;
            b.diag[r + 1] += cc;
            b.off1[r + 1] += -cc;
        }
        b.solve();
        self.curvature.extend_from_slice(&b.rhs[..m]);
        self.curvature_rate
            .extend(self.curvature.windows(2).map(|w| (w[1] - w[0]) / dt));
    }
}

/// A symmetric positive-definite matrix with bandwidth 2 (`off1[i] = H[i][i-1]`,
/// `off2[i] = H[i][i-2]`), its right-hand side, and an in-place banded Cholesky solve.
#[derive(Debug, Clone, Default)]
struct BandScratch {
    diag: Vec<f64>,
    off1: Vec<f64>,
    off2: Vec<f64>,
    rhs: Vec<f64>,
}

impl BandScratch {
    fn reset(&mut self, m: usize) {
        for v in [
            &mut self.diag,
            &mut self.off1,
            &mut self.off2,
            &mut self.rhs,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }

    /// Solves H x = rhs; x replaces rhs. The factor L overwrites the band.
    fn solve(&mut self) {
        let m = self.diag.len();
        let (l0, l1, l2) = (&mut self.diag, &mut self.off1, &mut self.off2);
        for i in 0..m {
            if i >= 2 {
                l2[i] /= l0[i - 2];
            }
            if i >= 1 {
                let sub = if i >= 2 { l2[i] * l1[i - 1] } else { 0.0 };
                l1[i] = (l1[i] - sub) / l0[i - 1];
            }
            l0[i] = (l0[i] - l1[i] * l1[i] - l2[i] * l2[i]).sqrt();
        }
        let x = &mut self.rhs;
        for i in 0..m {
            let mut v = x[i];
            if i >= 1 {
                v -= l1[i] * x[i - 1];
            }
            if i >= 2 {
                v -= l2[i] * x[i - 2];
            }
            x[i] = v / l0[i];
        }
        for i in (0..m).rev() {
            let mut v = x[i];
            if i + 1 < m {
                v -= l1[i + 1] * x[i + 1];
            }
            if i + 2 < m {
                v -= l2[i + 2] * x[i + 2];
            }
            x[i] = v / l0[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poses_from(v: impl Fn(f64) -> f64, kappa: f64, n: usize, dt: f64) -> Vec<Pose> {
        // Integrate exactly-known motion: speed v(t), constant curvature.
        let mut p = vec![Pose::default()];
        let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..n {
            let sp = v(k as f64 * dt);
            x += sp * th.cos() * dt;
            y += sp * th.sin() * dt;
            th = wrap_angle(th + sp * kappa * dt);
            p.push(Pose::new(x, y, th));
        }
        p
    }

    #[test]
    fn recovers_constant_speed_and_curvature() {
        let dt = 0.1;
        let poses = poses_from(|_| 8.0, 0.05, 40, dt);
        let mut f = ProfileFit::default();
        f.fit(&poses, dt, FitPenalties::default());
        assert_eq!(f.velocity.len(), 40);
        assert_eq!(f.acceleration.len(), 39);
        for (v, k) in f.velocity.iter().zip(&f.curvature) {
            assert!((v - 8.0).abs() < 1e-9, "{v}");
            assert!((k - 0.05).abs() < 1e-6, "{k}");
        }
    }

    #[test]
    fn recovers_constant_acceleration_on_a_straight_line() {
        let dt = 0.1;
        let poses = poses_from(|t| 2.0 + 1.5 * t, 0.0, 30, dt);
        let mut f = ProfileFit::default();
        f.fit(&poses, dt, FitPenalties::default());
        for a in &f.acceleration {
            assert!((a - 1.5).abs() < 1e-6, "{a}");
        }
        assert!(f.curvature.iter().all(|k| k.abs() < 1e-12));
    }

    #[test]
    fn banded_solve_matches_dense_normal_equations() {
        // The same velocity problem written densely in (v0, a) space, as nuPlan does.
        let dt = 0.1;
        let poses = poses_from(|t| 5.0 + (3.0 * t).sin(), 0.02, 12, dt);
        let m = 12;
        let lam = 1e-4;
        // A z with z = [v0, a_0..a_{m-2}]
        let mut ata = vec![vec![0.0; m]; m];
        let mut aty = vec![0.0; m];
        for k in 0..m {
            let th = poses[k].heading;
            let (dx, dy) = (poses[k + 1].x - poses[k].x, poses[k + 1].y - poses[k].y);
            let mut row_x = vec![0.0; m];
            let mut row_y = vec![0.0; m];
            row_x[0] = th.cos() * dt;
            row_y[0] = th.sin() * dt;
            for j in 1..=k {
                row_x[j] = th.cos() * dt * dt;
                row_y[j] = th.sin() * dt * dt;
            }
            for i in 0..m {
                aty[i] += row_x[i] * dx + row_y[i] * dy;
                for j in 0..m {
                    ata[i][j] += row_x[i] * row_x[j] + row_y[i] * row_y[j];
                }
            }
        }
        for r in 0..m - 2 {
            // R row: -a_r + a_{r+1}, columns shifted by one for v0.
            let idx = [(r + 1, -1.0), (r + 2, 1.0)];
            for &(i, wi) in &idx {
                for &(j, wj) in &idx {
                    ata[i][j] += lam * wi * wj;
                }
            }
        }
        let z = nalgebra::DMatrix::from_fn(m, m, |i, j| ata[i][j])
            .lu()
            .solve(&nalgebra::DVector::from_vec(aty))
            .unwrap();
        let mut f = ProfileFit::default();
        f.fit(&poses, dt, FitPenalties::default());
        assert!(
            (f.velocity[0] - z[0]).abs() < 1e-8,
            "{} {}",
            f.velocity[0],
            z[0]
        );
        for (a_band, a_dense) in f.acceleration.iter().zip(z.iter().skip(1)) {
            assert!((a_band - a_dense).abs() < 1e-6, "{a_band} {a_dense}");
        }
    }
}
