//! Tracker behaviour from the spec, on trajectories built here: convergence from initial
//! offsets, the stopping branch, log replay with perfect tracking reproducing the log.

use gapsim_env::dynamics::ActuatorConfig;
use gapsim_env::dynamics::{Command, KinematicBicycle, MotionModel, VehicleModel};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{ControllerKind, IlqrTracker, LqrTracker, SplitTracker, Tracker};
use gapsim_env::trajectory::Trajectory;
use proptest::prelude::*;

const DT: i64 = 100_000;

/// A logged drive: constant speed `v` along a circle of curvature `kappa` (0: straight),
/// sampled at 10 Hz for `seconds`.
fn log(v: f64, kappa: f64, seconds: f64) -> Vec<EgoState> {
    let n = (seconds * 10.0).round() as i64;
    let (mut x, mut y, mut h) = (0.0f64, 0.0f64, 0.0f64);
    (0..=n)
        .map(|k| {
            let s = EgoState {
                time_us: k * DT,
                x,
                y,
                heading: gapsim_env::geometry::wrap_angle(h),
                vx: v,
                steering_angle: (kappa * 3.089f64).atan(),
                ..Default::default()
            };
            x += v * h.cos() * 0.1;
            y += v * h.sin() * 0.1;
            h += v * kappa * 0.1;
            s
        })
        .collect()
}

/// Closed loop of log replay (8 s horizon) + a controller, as the simulator runs it.
fn closed_loop(
    kind: ControllerKind,
    log: &[EgoState],
    start: EgoState,
    steps: usize,
) -> Vec<EgoState> {
    let mut c = kind
        .build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap();
    c.reset(&start);
    let mut traj = Trajectory::default();
    let mut s = start;
    let mut out = vec![s];
    for k in 0..steps {
        let now = k as i64 * DT;
        let hi = log.partition_point(|e| e.time_us <= now + 8_000_000);
        traj.assign(&log[k..hi]).unwrap();
        s = c.step(now, now + DT, &s, &traj).unwrap();
        out.push(s);
    }
    out
}

/// Distance from the ego rear axle to the logged path (polyline through the log poses).
fn cross_track_error(s: &EgoState, log: &[EgoState]) -> f64 {
    log.windows(2)
        .map(|w| {
            let (ax, ay, bx, by) = (w[0].x, w[0].y, w[1].x, w[1].y);
            let (dx, dy) = (bx - ax, by - ay);
            let len2 = dx * dx + dy * dy;
            let u = if len2 > 0.0 {
                (((s.x - ax) * dx + (s.y - ay) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (s.x - ax - u * dx).hypot(s.y - ay - u * dy)
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn perfect_tracking_replays_the_log_exactly() {
    let l = log(7.0, 0.02, 12.0);
    let states = closed_loop(ControllerKind::Perfect, &l, l[0], 100);
    for (s, r) in states.iter().zip(&l) {
        assert!((s.x - r.x).abs() < 1e-9 && (s.y - r.y).abs() < 1e-9);
        assert_eq!(s.yaw_rate, 0.0);
    }
}

#[test]
fn lqr_stopping_branch_is_a_p_controller() {
    // Standing reference, ego creeping at 0.1 m/s: a = -0.5 (0.1 - 0), no steering.
    let l = log(0.0, 0.0, 10.0);
    let ego = EgoState {
        vx: 0.1,
        ..Default::default()
    };
    let traj = Trajectory::new(l[..81].to_vec()).unwrap();
    let c = LqrTracker::default().track(0, DT, &ego, &traj).unwrap();
    assert!((c.accel + 0.05).abs() < 1e-12, "{c:?}");
    assert_eq!(c.steering_rate, 0.0);
}

#[test]
fn lqr_longitudinal_gain_is_ten_elevenths() {
    // Reference at 10 m/s, ego at 8 m/s on the line: a = 10/11 (v_ref - v0).
    let l = log(10.0, 0.0, 10.0);
    let ego = EgoState {
        vx: 8.0,
        ..Default::default()
    };
    let traj = Trajectory::new(l[..81].to_vec()).unwrap();
    let c = LqrTracker::default().track(0, DT, &ego, &traj).unwrap();
    assert!((c.accel - 10.0 / 11.0 * 2.0).abs() < 1e-6, "{c:?}");
    assert!(c.steering_rate.abs() < 1e-9);
}

#[test]
fn the_split_tracker_takes_ilqrs_acceleration_and_lqrs_steering_rate() {
    // On a curve at 10 m/s, the ego 2 m/s slow, 0.5 m off the path and with its wheels
    // straight, both trackers accelerate and steer, with different numbers: the split
    // command is iLQR's acceleration with LQR's steering rate, each to the bit.
    let l = log(10.0, 0.05, 10.0);
    let ego = EgoState {
        y: 0.5,
        vx: 8.0,
        ..Default::default()
    };
    let traj = Trajectory::new(l[..81].to_vec()).unwrap();
    let lqr = LqrTracker::default().track(0, DT, &ego, &traj).unwrap();
    let ilqr = IlqrTracker::default().track(0, DT, &ego, &traj).unwrap();
    let split = SplitTracker::default().track(0, DT, &ego, &traj).unwrap();
    assert!((lqr.accel - ilqr.accel).abs() > 0.05, "{lqr:?} {ilqr:?}");
    assert!(
        (lqr.steering_rate - ilqr.steering_rate).abs() > 0.01,
        "{lqr:?} {ilqr:?}"
    );
    assert_eq!(split, Command::new(ilqr.accel, lqr.steering_rate));
    // the controller of that name drives with it
    let kind = ControllerKind::from_name("ilqr-lqr").unwrap();
    assert_eq!(kind.name(), "ilqr-lqr");
    let mut c = kind
        .build(VehicleModel::default(), ActuatorConfig::default())
        .unwrap();
    c.reset(&ego);
    let next = c.step(0, DT, &ego, &traj).unwrap();
    let want = KinematicBicycle::default().propagate(&ego, split, DT);
    assert_eq!((next.x, next.y, next.vx), (want.x, want.y, want.vx));
}

#[test]
fn zero_command_keeps_a_straight_course() {
    let m = KinematicBicycle::default();
    let mut s = EgoState {
        vx: 12.0,
        ..Default::default()
    };
    for _ in 0..50 {
        s = m.propagate(&s, Command::default(), DT);
    }
    assert!((s.x - 12.0 * 5.0).abs() < 1e-9 && s.y == 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn lqr_and_ilqr_converge_from_offsets(
        offset in -1.0f64..1.0,
        heading in -0.08f64..0.08,
        v in 4.0f64..15.0,
        kappa in -0.02f64..0.02,
    ) {
        let l = log(v, kappa, 25.0);
        let start = EgoState {
            y: offset,
            heading,
            ..l[0]
        };
        for kind in [ControllerKind::Lqr, ControllerKind::Ilqr] {
            let states = closed_loop(kind, &l, start, 150);
            let final_err = cross_track_error(states.last().unwrap(), &l);
            // nuPlan's trackers keep a small steady-state bias in curves (model mismatch between
            // the 0.2 s Euler model inside the iLQR / the lumped LQR and the simulated bicycle),
            // growing with the lateral acceleration v^2 kappa.
            let bound = 0.05 + 0.06 * v * v * kappa.abs();
            prop_assert!(final_err < bound, "{}: final cross-track error {final_err} > {bound}", kind.name());
            let speed_err = (states.last().unwrap().vx - v).abs();
            prop_assert!(speed_err < 0.2, "{}: final speed error {speed_err}", kind.name());
        }
    }
}
