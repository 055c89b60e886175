//! PlanTF's training augmentation: perturb the ego's current state and re-normalise the
//! whole sample to the perturbed pose, so that the model learns to return to the expert's
//! future from a state slightly off it.
//!
//! With probability p (0.5) uniform noise is drawn for the ego's current state: x +-1.0 m,
//! y +-0.75 m, yaw +-0.35 rad (in the ego frame), v +-1 m/s (clamped at 0), a +-0.5 m/s^2,
//! steering +-0.2 rad. The sample is left unchanged when the perturbed ego box overlaps any
//! other agent's box at the current step. Otherwise, by [`PerturbationMode`]:
//! - [`PerturbationMode::Renormalize`] (PlanTF): the ego's current pose becomes the
//!   perturbed one and every position, vector, heading, velocity, map point, polygon centre
//!   and target is expressed in the frame of that pose (the ego's current pose is then 0);
//!   the map validity mask is recomputed in the new frame (polygons are kept even if none
//!   of their points stays valid); the ego target becomes the expert's future seen from the
//!   perturbed pose; agent targets (displacements) are rotated. The ego's current velocity
//!   becomes (v', vy) in its new body frame.
//! - [`PerturbationMode::NoRenormalize`] (the paper's ablation): only `current_state`'s v,
//!   a and steering and the ego's current pose (agent row 0, last step: position and
//!   heading) change; the frame, `current_state`'s x, y, yaw and the targets stay.
//! - [`PerturbationMode::Off`]: nothing changes.
//!
//! With `refine_steps` N > 0 (off in planTF, which keeps the expert's future unchanged), a
//! re-normalised sample's first N ego target poses are replaced by a path that a vehicle
//! can drive from the perturbed state back to the expert: per axis a quintic polynomial
//! from the perturbed pose (position 0, velocity (v', 0), acceleration (a', 0)) to the
//! expert's target at step N (its position and the velocity and acceleration of its
//! central differences), headings along the path's direction (linearly blended where it
//! moves slower than 0.2 m/s). Without it the network learns a snap back of up to 1 m and
//! 0.35 rad within the first 0.1 s, which perfect tracking then drives.

use gapsim_env::geometry::{wrap_angle, OrientedBox, Pose};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::sample::SceneFeatures;
use super::{FeatureConfig, Frame};

/// How the perturbation is applied (the paper's ablation switches).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerturbationMode {
    /// No perturbation.
    Off,
    /// Perturb and re-normalise the sample to the perturbed pose (PlanTF).
    #[default]
    Renormalize,
    /// Perturb the ego's current state only; frame and targets unchanged.
    NoRenormalize,
}

/// Half widths of the uniform noise on the ego's current state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StateNoise {
    /// x, along the ego heading [m] (1.0).
    pub x: f64,
    /// y, to the left [m] (0.75).
    pub y: f64,
    /// Yaw [rad] (0.35).
    pub yaw: f64,
    /// Longitudinal velocity [m/s] (1.0).
    pub v: f64,
    /// Longitudinal acceleration [m/s^2] (0.5).
    pub a: f64,
    /// Steering angle [rad] (0.2).
    pub steering: f64,
}

impl Default for StateNoise {
    fn default() -> Self {
        Self {
            x: 1.0,
            y: 0.75,
            yaw: 0.35,
            v: 1.0,
            a: 0.5,
            steering: 0.2,
        }
    }
}

/// The augmentation's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// How the perturbation is applied.
    pub mode: PerturbationMode,
    /// Probability of perturbing a sample (0.5).
    pub probability: f64,
    /// Noise half widths.
    pub noise: StateNoise,
    /// Ego target poses re-planned from the perturbed state (0: the expert's future
    /// unchanged, as planTF; see the module docs).
    pub refine_steps: usize,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            mode: PerturbationMode::default(),
            probability: 0.5,
            noise: StateNoise::default(),
            refine_steps: 0,
        }
    }
}

/// One draw of the noise, in the sample's frame (the ego's current pose is the origin).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Perturbation {
    /// x offset of the rear axle [m].
    pub dx: f64,
    /// y offset of the rear axle [m].
    pub dy: f64,
    /// Yaw offset [rad].
    pub dyaw: f64,
    /// Velocity offset [m/s] (the result is clamped at 0).
    pub dv: f64,
    /// Acceleration offset [m/s^2].
    pub da: f64,
    /// Steering offset [rad].
    pub dsteering: f64,
}

/// Applies [`AugmentConfig`] to samples built with a given [`FeatureConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct Augmenter {
    config: AugmentConfig,
    rear_axle_to_center: f64,
    valid_box: f64,
}

impl Augmenter {
    /// An augmenter for samples built with `features` (its vehicle and validity box).
    pub fn new(config: AugmentConfig, features: &FeatureConfig) -> Self {
        Self {
            config,
            rear_axle_to_center: features.vehicle.rear_axle_to_center,
            valid_box: features.valid_box,
        }
    }

    /// The settings.
    pub fn config(&self) -> &AugmentConfig {
        &self.config
    }

    /// Draws a perturbation (uniform in each half width).
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> Perturbation {
        let n = &self.config.noise;
        let mut u = |half: f64| (rng.random::<f64>() * 2.0 - 1.0) * half;
        Perturbation {
            dx: u(n.x),
            dy: u(n.y),
            dyaw: u(n.yaw),
            dv: u(n.v),
            da: u(n.a),
            dsteering: u(n.steering),
        }
    }

    /// With the configured probability, draws a perturbation and applies it (see the module
    /// docs). Returns the perturbation when the sample was changed, `None` when it was left
    /// unchanged (mode off, not drawn, or the perturbed ego box collides).
    pub fn augment<R: Rng + ?Sized>(
        &self,
        sample: &mut SceneFeatures,
        rng: &mut R,
    ) -> Option<Perturbation> {
        if self.config.mode == PerturbationMode::Off {
            return None;
        }
        if rng.random::<f64>() >= self.config.probability {
            return None;
        }
        let p = self.draw(rng);
        self.apply(sample, &p).then_some(p)
    }

    /// Applies `p` by the configured mode; false (sample unchanged) when the mode is off or
    /// the perturbed ego box overlaps another agent's box at the current step.
    pub fn apply(&self, sample: &mut SceneFeatures, p: &Perturbation) -> bool {
        if self.config.mode == PerturbationMode::Off || self.collides(sample, p) {
            return false;
        }
        let t = sample.current_step();
        let k = sample.at(0, t);
        let v = (sample.current_state[3] as f64 + p.dv).max(0.0);
        sample.current_state[3] = v as f32;
        sample.current_state[4] += p.da as f32;
        sample.current_state[5] += p.dsteering as f32;
        match self.config.mode {
            PerturbationMode::Off => unreachable!("handled above"),
            PerturbationMode::NoRenormalize => {
                sample.agent_position[2 * k] = p.dx as f32;
                sample.agent_position[2 * k + 1] = p.dy as f32;
                sample.agent_heading[k] = p.dyaw as f32;
            }
            PerturbationMode::Renormalize => {
                // the current velocity in the ego's body frame, its longitudinal part perturbed
                let h = sample.agent_heading[k] as f64;
                let (vx, vy) = (
                    sample.agent_velocity[2 * k] as f64,
                    sample.agent_velocity[2 * k + 1] as f64,
                );
                let body_vy = Frame::new(0.0, 0.0, h).vector(vx, vy)[1];
                renormalize(sample, [p.dx, p.dy, p.dyaw], self.valid_box);
                sample.agent_position[2 * k] = 0.0;
                sample.agent_position[2 * k + 1] = 0.0;
                sample.agent_heading[k] = 0.0;
                sample.agent_velocity[2 * k] = v as f32;
                sample.agent_velocity[2 * k + 1] = body_vy as f32;
                if self.config.refine_steps > 0 {
                    let a = f64::from(sample.current_state[4]);
                    refine_target(sample, self.config.refine_steps, v, a);
                }
            }
        }
        true
    }

    /// Whether the ego box at the perturbed pose overlaps the box of any other agent valid
    /// at the current step.
    pub fn collides(&self, sample: &SceneFeatures, p: &Perturbation) -> bool {
        let t = sample.current_step();
        let [width, length] = sample.shape(0, t);
        let ego = OrientedBox::new(
            Pose::new(p.dx, p.dy, p.dyaw).forward(self.rear_axle_to_center),
            length as f64,
            width as f64,
        );
        (1..sample.agents).any(|a| {
            if !sample.valid(a, t) {
                return false;
            }
            let [x, y] = sample.position(a, t);
            let [w, l] = sample.shape(a, t);
            let other = OrientedBox::new(
                Pose::new(x as f64, y as f64, sample.heading(a, t) as f64),
                l as f64,
                w as f64,
            );
            ego.intersects(&other)
        })
    }
}

/// Re-expresses pair `k` of `points` as a point and pair `k` of `vectors` as a vector in
/// frame `f` (both interleaved x, y).
fn move_pair(f: &Frame, points: &mut [f32], vectors: &mut [f32], k: usize) {
    let p = f.point(points[2 * k] as f64, points[2 * k + 1] as f64);
    points[2 * k] = p[0] as f32;
    points[2 * k + 1] = p[1] as f32;
    let v = f.vector(vectors[2 * k] as f64, vectors[2 * k + 1] as f64);
    vectors[2 * k] = v[0] as f32;
    vectors[2 * k + 1] = v[1] as f32;
}

/// Expresses the whole sample in the frame of `pose` = (x, y, heading), given in the
/// sample's current frame: agent positions, headings and velocities at valid steps (invalid
/// steps stay 0), map points, vectors, orientations and polygon centres, the map validity
/// mask (recomputed with the box half size `valid_box`), the targets (ego row: positions
/// and wrapped headings; agents: displacements rotated), `current_state`'s x, y, yaw (set
/// to 0) and the global `origin`.
pub fn renormalize(sample: &mut SceneFeatures, pose: [f64; 3], valid_box: f64) {
    let f = Frame::new(pose[0], pose[1], pose[2]);
    let dyaw = pose[2] as f32;
    let n = sample.agents * sample.steps;
    for k in 0..n {
        if !sample.agent_valid_mask[k] {
            continue;
        }
        move_pair(
            &f,
            &mut sample.agent_position,
            &mut sample.agent_velocity,
            k,
        );
        sample.agent_heading[k] -= dyaw;
    }
    let pts = sample.map_point_position.len() / 2;
    for k in 0..pts {
        move_pair(
            &f,
            &mut sample.map_point_position,
            &mut sample.map_point_vector,
            k,
        );
    }
    for o in &mut sample.map_point_orientation {
        *o -= dyaw;
    }
    for c in sample.map_polygon_center.chunks_exact_mut(3) {
        let p = f.point(c[0] as f64, c[1] as f64);
        c[0] = p[0] as f32;
        c[1] = p[1] as f32;
        c[2] -= dyaw;
    }
    let pp = sample.points;
    for m in 0..sample.polygons {
        for i in 0..pp {
            let [x, y] = sample.map_point(m, 0, i);
            sample.map_valid_mask[m * pp + i] =
                (x as f64).abs() < valid_box && (y as f64).abs() < valid_box;
        }
    }
    if let Some(t) = &mut sample.target {
        let fs = t.future_steps;
        for k in 0..sample.agents * fs {
            if !t.valid[k] {
                continue;
            }
            let (x, y) = (t.target[3 * k] as f64, t.target[3 * k + 1] as f64);
            if k < fs {
                // the ego: its future positions seen from the new pose
                let p = f.point(x, y);
                t.target[3 * k] = p[0] as f32;
                t.target[3 * k + 1] = p[1] as f32;
                t.target[3 * k + 2] = wrap_angle(t.target[3 * k + 2] as f64 - pose[2]) as f32;
            } else {
                let v = f.vector(x, y);
                t.target[3 * k] = v[0] as f32;
                t.target[3 * k + 1] = v[1] as f32;
            }
        }
    }
    sample.current_state[0] = 0.0;
    sample.current_state[1] = 0.0;
    sample.current_state[2] = 0.0;
    let o = Frame::new(0.0, 0.0, -sample.origin[2]).vector(pose[0], pose[1]);
    sample.origin = [
        sample.origin[0] + o[0],
        sample.origin[1] + o[1],
        sample.origin[2] + pose[2],
    ];
}

/// Future step length of the targets [s] (10 Hz).
const TARGET_DT: f64 = 0.1;
/// Below this speed a refined pose's heading is blended, not taken from the path.
const REFINE_MIN_SPEED: f64 = 0.2;

/// Replaces the ego's first `steps` target poses (future steps 0..steps-1, 0.1 s apart) by
/// a quintic path from the origin at speed `v` and acceleration `a` along x to the target
/// at step `steps` (see the module docs). Leaves the target unchanged when that step or its
/// neighbours (for the end velocity and acceleration) are not valid.
pub fn refine_target(sample: &mut SceneFeatures, steps: usize, v: f64, a: f64) {
    let Some(t) = &mut sample.target else {
        return;
    };
    let fs = t.future_steps;
    // the end state from central differences at step n = steps (0-based: index steps - 1)
    let end = steps - 1;
    if end + 1 >= fs || !(end.saturating_sub(1)..=end + 1).all(|k| t.valid[k]) {
        return;
    }
    let xy = |k: Option<usize>, axis: usize| match k {
        Some(k) => f64::from(t.target[3 * k + axis]),
        None => 0.0, // the current pose, the origin
    };
    let before = end.checked_sub(1);
    let duration = steps as f64 * TARGET_DT;
    let mut coef = [[0.0; 6]; 2];
    for (axis, c) in coef.iter_mut().enumerate() {
        let (p0, p1, p2) = (
            xy(before, axis),
            xy(Some(end), axis),
            xy(Some(end + 1), axis),
        );
        let (v1, a1) = (
            (p2 - p0) / (2.0 * TARGET_DT),
            (p2 - 2.0 * p1 + p0) / (TARGET_DT * TARGET_DT),
        );
        let (v0, a0) = if axis == 0 { (v, a) } else { (0.0, 0.0) };
        *c = quintic(0.0, v0, a0, p1, v1, a1, duration);
    }
    let end_heading = f64::from(t.target[3 * end + 2]);
    for k in 0..end {
        let time = (k + 1) as f64 * TARGET_DT;
        let [x, y] = [eval(&coef[0], time, 0), eval(&coef[1], time, 0)];
        let [dx, dy] = [eval(&coef[0], time, 1), eval(&coef[1], time, 1)];
        let heading = if dx.hypot(dy) >= REFINE_MIN_SPEED {
            dy.atan2(dx)
        } else {
            end_heading * time / duration
        };
        t.target[3 * k] = x as f32;
        t.target[3 * k + 1] = y as f32;
        t.target[3 * k + 2] = wrap_angle(heading) as f32;
    }
}

/// Coefficients c0..c5 of the quintic with the given position, velocity and acceleration
/// at 0 and at `t`.
fn quintic(p0: f64, v0: f64, a0: f64, p1: f64, v1: f64, a1: f64, t: f64) -> [f64; 6] {
    let (t2, t3) = (t * t, t * t * t);
    let (t4, t5) = (t3 * t, t3 * t2);
    // the three conditions at t on c3, c4, c5 after the ones at 0 fix c0, c1, c2
    let d0 = p1 - (p0 + v0 * t + 0.5 * a0 * t2);
    let d1 = v1 - (v0 + a0 * t);
    let d2 = a1 - a0;
    [
        p0,
        v0,
        0.5 * a0,
        (20.0 * d0 - 8.0 * d1 * t + d2 * t2) / (2.0 * t3),
        (-30.0 * d0 + 14.0 * d1 * t - 2.0 * d2 * t2) / (2.0 * t4),
        (12.0 * d0 - 6.0 * d1 * t + d2 * t2) / (2.0 * t5),
    ]
}

/// The polynomial `c` (or its first derivative) at `t`.
fn eval(c: &[f64; 6], t: f64, derivative: usize) -> f64 {
    match derivative {
        0 => c.iter().rev().fold(0.0, |acc, &ci| acc * t + ci),
        _ => (1..6).rev().fold(0.0, |acc, i| acc * t + i as f64 * c[i]),
    }
}

#[cfg(test)]
mod refine_tests {
    use super::*;

    #[test]
    fn the_quintic_meets_its_six_conditions() {
        let (p0, v0, a0, p1, v1, a1, t) = (0.3, 4.0, -0.5, 9.0, 5.0, 0.8, 2.0);
        let c = quintic(p0, v0, a0, p1, v1, a1, t);
        let second =
            |x: f64| 2.0 * c[2] + 6.0 * c[3] * x + 12.0 * c[4] * x * x + 20.0 * c[5] * x * x * x;
        for (got, want) in [
            (eval(&c, 0.0, 0), p0),
            (eval(&c, 0.0, 1), v0),
            (second(0.0), a0),
            (eval(&c, t, 0), p1),
            (eval(&c, t, 1), v1),
            (second(t), a1),
        ] {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }
}
