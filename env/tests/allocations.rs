//! The per-step hot path allocates nothing once warm: tracker calls and model steps reuse
//! their buffers. Counted with a global allocator wrapper (this file holds a single test so
//! that no other test allocates concurrently).

use gapsim_env::dynamics::{Command, DynamicBicycle, KinematicBicycle, MotionModel};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{IlqrTracker, LqrTracker, Tracker};
use gapsim_env::trajectory::Trajectory;

use gapsim_alloc_count::{allocations, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn closed_loop_step_allocates_nothing_after_warm_up() {
    let log: Vec<EgoState> = (0..=200)
        .map(|k| EgoState {
            time_us: k * 100_000,
            x: 8.0 * k as f64 * 0.1,
            vx: 8.0,
            ..Default::default()
        })
        .collect();
    let mut traj = Trajectory::default();
    let mut lqr = LqrTracker::default();
    let mut ilqr = IlqrTracker::default();
    let kin = KinematicBicycle::default();
    let dynm = DynamicBicycle::default();
    let mut s = EgoState {
        y: 0.5,
        vx: 7.0,
        ..Default::default()
    };
    let mut step = |k: usize, s: &mut EgoState| {
        let now = k as i64 * 100_000;
        traj.assign(&log[k..k + 81]).unwrap();
        let a = lqr.track(now, now + 100_000, s, &traj).unwrap();
        let b = ilqr.track(now, now + 100_000, s, &traj).unwrap();
        let _ = dynm.propagate(s, b, 100_000);
        *s = kin.propagate(s, Command::new(a.accel, a.steering_rate), 100_000);
    };
    for k in 0..5 {
        step(k, &mut s);
    }
    let before = allocations();
    for k in 5..100 {
        step(k, &mut s);
    }
    let after = allocations();
    assert_eq!(after - before, 0, "allocations in 95 warm steps");
}
