//! PlanTF's closed-loop wiring as planTF runs it: the ego turn features under perfect
//! tracking (derived from the simulated headings, not from the states' yaw-rate field, which
//! perfect tracking leaves 0) and the replan interval (the last plan is followed between
//! replans, its first pose dropped).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use gapsim_env::planner::{PlanError, Planner, PlannerInput};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{Episode, SimMode};
use gapsim_env::tracker::PerfectTracking;
use gapsim_env::trajectory::Trajectory;
use gapsim_planner::batch::Batch;
use gapsim_planner::features::{FeatureBuilder, FeatureConfig};
use gapsim_planner::neural::{NeuralPlanner, PlanNetwork};
use gapsim_planner::plan::poses_to_trajectory;
use gapsim_planner::PlannerError;
use tch::{Kind, Tensor};

const WHEEL_BASE: f64 = 3.089;

fn scenario() -> Scenario {
    generate(ScenarioType::HighMagnitudeSpeed, 3).expect("a generated scenario")
}

/// Poses on a circle of radius `r` (left turn for r > 0) at `v` m/s, in the ego frame.
fn arc(v: f64, r: f64) -> Vec<[f32; 3]> {
    (1..=80)
        .map(|i| {
            let th = v * 0.1 * i as f64 / r;
            [
                (r * th.sin()) as f32,
                (r * (1.0 - th.cos())) as f32,
                th as f32,
            ]
        })
        .collect()
}

/// A planner that always plans the same arc from wherever the ego is.
struct ArcPlanner {
    v: f64,
    r: f64,
}

impl Planner for ArcPlanner {
    fn name(&self) -> &str {
        "arc"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        let poses = arc(self.v, self.r);
        poses_to_trajectory(
            "arc",
            input.ego_history,
            &poses,
            &mut Vec::new(),
            &mut Vec::new(),
            out,
        )
    }
}

/// Runs `steps` iterations of the arc planner under perfect tracking and returns the
/// features' current state at the last one.
fn turn_features(v: f64, r: f64, steps: usize) -> ([f32; 7], f64) {
    let s = scenario();
    let mut ep = Episode::new();
    ep.reset(&s, SimMode::ClosedLoopNonReactive, 0, None, false)
        .unwrap();
    let mut planner = ArcPlanner { v, r };
    let mut tracker = PerfectTracking;
    for _ in 0..steps {
        ep.plan(&s, &mut planner).unwrap();
        ep.drive(&s, SimMode::ClosedLoopNonReactive, &mut tracker)
            .unwrap();
    }
    // perfect tracking puts the ego on the plan's states, whose yaw rate is 0 (nuPlan's)
    let field = ep.ego().yaw_rate;
    let mut builder = FeatureBuilder::new(&s, FeatureConfig::default()).unwrap();
    let (input, _) = ep.planner_io(&s);
    (builder.build(&input).current_state, field)
}

#[test]
fn in_a_curve_under_perfect_tracking_the_turn_features_are_the_kinematic_ones() {
    // 8 m/s on a 40 m circle: yaw rate v / r = 0.2 rad/s, steering atan(L / r)
    let (state, field) = turn_features(8.0, 40.0, 12);
    assert_eq!(field, 0.0, "perfect tracking's states carry no yaw rate");
    assert!((state[3] as f64 - 8.0).abs() < 1e-2, "speed {state:?}");
    assert!(
        (state[6] as f64 - 0.2).abs() < 1e-5,
        "yaw rate {} (kinematic 0.2)",
        state[6]
    );
    let steering = (WHEEL_BASE / 40.0).atan();
    assert!(
        (state[5] as f64 - steering).abs() < 1e-4,
        "steering {} (kinematic {steering})",
        state[5]
    );
    // a constant-speed arc: the Savitzky-Golay acceleration is small (the circle's chord
    // effect and the start from the logged speed have left the 5-sample window)
    assert!(state[4].abs() < 0.05, "acceleration {}", state[4]);
    // a right turn mirrors it
    let (right, _) = turn_features(8.0, -40.0, 12);
    assert!((right[6] as f64 + 0.2).abs() < 1e-5 && (right[5] as f64 + steering).abs() < 1e-4);
}

#[test]
fn near_standstill_the_turn_features_are_zero() {
    // 0.1 m/s on a 2 m circle: 0.05 rad/s of heading change, but below planTF's 0.2 m/s
    let (state, _) = turn_features(0.1, 2.0, 12);
    assert!(state[3].abs() < 0.2, "speed {}", state[3]);
    assert_eq!((state[5], state[6]), (0.0, 0.0));
}

/// A network that plans a straight line at 5 m/s and counts its forward passes.
struct Straight {
    features: FeatureConfig,
    calls: Arc<AtomicUsize>,
}

impl PlanNetwork for Straight {
    fn name(&self) -> &str {
        "straight"
    }

    fn feature_config(&self) -> &FeatureConfig {
        &self.features
    }

    fn plan_poses(&self, batch: &Batch) -> Result<Tensor, PlannerError> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        let b = batch.current_state.size()[0];
        let one: Vec<f32> = (1..=80).flat_map(|i| [0.5 * i as f32, 0.0, 0.0]).collect();
        Ok(Tensor::from_slice(&one)
            .view([1, 80, 3])
            .repeat([b, 1, 1])
            .to_kind(Kind::Float))
    }
}

fn straight(interval: usize) -> (NeuralPlanner<Straight>, Arc<AtomicUsize>) {
    let calls = Arc::new(AtomicUsize::new(0));
    let net = Straight {
        features: FeatureConfig::default(),
        calls: calls.clone(),
    };
    let planner = NeuralPlanner::new(net, 8)
        .with_replan_interval(interval)
        .unwrap();
    (planner, calls)
}

#[test]
fn between_replans_the_last_plan_is_followed_without_its_first_pose() {
    let s = scenario();
    let (mut planner, calls) = straight(3);
    let mut ep = Episode::new();
    ep.reset(&s, SimMode::ClosedLoopNonReactive, 0, None, false)
        .unwrap();
    let mut tracker = PerfectTracking;
    let mut plans: Vec<Trajectory> = Vec::new();
    for _ in 0..7 {
        ep.plan(&s, &mut planner).unwrap();
        plans.push(ep.trajectory().clone());
        ep.drive(&s, SimMode::ClosedLoopNonReactive, &mut tracker)
            .unwrap();
    }
    // the network planned at steps 0, 3 and 6 only
    assert_eq!(calls.load(Ordering::Relaxed), 3);
    // step 1 follows step 0's plan: its poses are plan 0's from the second on, at times
    // 0.1 s, 0.2 s, ... after the new current time
    let (p0, p1) = (plans[0].states(), plans[1].states());
    assert_eq!(p0.len(), 81);
    assert_eq!(p1.len(), 80);
    assert_eq!(p1[0].time_us, p0[1].time_us);
    for k in 1..p1.len() {
        let (a, b) = (&p1[k], &p0[k + 1]);
        assert_eq!((a.x, a.y, a.heading), (b.x, b.y, b.heading), "pose {k}");
        assert_eq!(a.time_us, p1[0].time_us + k as i64 * 100_000);
    }
    // step 2 drops one more, step 3 plans anew (81 states)
    assert_eq!(plans[2].states().len(), 79);
    assert_eq!(plans[3].states().len(), 81);
    assert_eq!(plans[6].states().len(), 81);
    // under perfect tracking the followed plan is the one planned: same 5 m/s throughout
    for p in &plans[1..3] {
        for st in &p.states()[1..] {
            assert!((st.vx - 5.0).abs() < 1e-3, "{st:?}");
        }
    }
}

#[test]
fn every_episode_starts_with_a_plan_and_bad_intervals_are_refused() {
    let s = scenario();
    let (mut planner, calls) = straight(5);
    let mut ep = Episode::new();
    let mut tracker = PerfectTracking;
    for start in [0, 10] {
        ep.reset(&s, SimMode::ClosedLoopNonReactive, start, None, false)
            .unwrap();
        for _ in 0..2 {
            ep.plan(&s, &mut planner).unwrap();
            ep.drive(&s, SimMode::ClosedLoopNonReactive, &mut tracker)
                .unwrap();
        }
    }
    // one plan per episode start, although the second episode starts at iteration 10
    assert_eq!(calls.load(Ordering::Relaxed), 2);
    for bad in [0, 41] {
        let net = Straight {
            features: FeatureConfig::default(),
            calls: Arc::new(AtomicUsize::new(0)),
        };
        let err = NeuralPlanner::new(net, 8)
            .with_replan_interval(bad)
            .err()
            .expect("refused");
        assert!(err.to_string().contains("replan_interval"), "{err}");
    }
}
