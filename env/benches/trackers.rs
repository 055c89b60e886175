//! Criterion benchmarks of the hot paths of one closed-loop step on one core: a kinematic
//! bicycle step, an LQR tracker call and an iLQR tracker call on an 8 s / 81-pose trajectory.

use criterion::{criterion_group, criterion_main, Criterion};
use gapsim_env::dynamics::{Command, DynamicBicycle, KinematicBicycle, MotionModel};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{IlqrTracker, LqrTracker, Tracker};
use gapsim_env::trajectory::Trajectory;
use std::hint::black_box;

/// An 8 s, 81-pose trajectory: a 10 m/s curve of radius 40 m that slows to 6 m/s.
fn curve() -> Trajectory {
    let mut states = Vec::new();
    let (mut x, mut y, mut h) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..=80 {
        let t = k as f64 * 0.1;
        let v = 10.0 - 0.5 * t;
        states.push(EgoState {
            time_us: k * 100_000,
            x,
            y,
            heading: h,
            vx: v,
            ax: -0.5,
            ..Default::default()
        });
        x += v * h.cos() * 0.1;
        y += v * h.sin() * 0.1;
        h += v / 40.0 * 0.1;
    }
    Trajectory::new(states).unwrap()
}

fn ego() -> EgoState {
    EgoState {
        x: 0.2,
        y: -0.3,
        heading: 0.02,
        vx: 9.5,
        ..Default::default()
    }
}

fn benches(c: &mut Criterion) {
    let traj = curve();
    let state = ego();
    let kin = KinematicBicycle::default();
    c.bench_function("kinematic_bicycle_step", |b| {
        b.iter(|| {
            kin.propagate(
                black_box(&state),
                black_box(Command::new(0.5, 0.1)),
                100_000,
            )
        })
    });
    let dynm = DynamicBicycle::default();
    c.bench_function("dynamic_bicycle_step", |b| {
        b.iter(|| {
            dynm.propagate(
                black_box(&state),
                black_box(Command::new(0.5, 0.1)),
                100_000,
            )
        })
    });
    // Each call gets a freshly assigned trajectory, as in the simulator (the LQR reuses its
    // profile fit only while the trajectory is unchanged).
    let states = traj.states().to_vec();
    let mut fresh = Trajectory::default();
    let mut lqr = LqrTracker::default();
    c.bench_function("lqr_track_81_poses", |b| {
        b.iter(|| {
            fresh.assign(black_box(&states)).unwrap();
            lqr.track(0, 100_000, black_box(&state), &fresh).unwrap()
        })
    });
    let mut ilqr = IlqrTracker::default();
    c.bench_function("ilqr_track_81_poses", |b| {
        b.iter(|| {
            ilqr.track(0, 100_000, black_box(&state), black_box(&traj))
                .unwrap()
        })
    });
}

criterion_group!(trackers, benches);
criterion_main!(trackers);
