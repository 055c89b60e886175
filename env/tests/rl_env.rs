//! The vectorized tracking environment: it is the simulator (LQR commands through it
//! reproduce `simulate` exactly), it is deterministic whatever the thread count, and its
//! autoreset, errors and observations behave as documented in docs/rl-env.md.

use gapsim_env::dynamics::{ActuatorConfig, Command, VehicleModel};
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::planner::{BatchPlanner, LogReplay, PlanError, Planner, PlannerInput};
use gapsim_env::rl::{
    observation_size, ActionConfig, AutoresetMode, BaseTracker, DoneReason, EnvConfig, EnvPlanner,
    EpisodeOrder, ObservationConfig, Perturbation, PlanNoise, RewardWeights, RlError,
    TerminationConfig, TrackingTarget, VecEnv, VectorEnv, MAX_NUM_ENVS, REWARD_TERMS,
};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{simulate, SimMode};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::{ControllerKind, LqrTracker, Tracker};
use gapsim_env::trajectory::Trajectory;
use std::sync::Arc;

fn scenarios(types: &[(ScenarioType, u64)]) -> Arc<[Scenario]> {
    types
        .iter()
        .map(|&(t, seed)| generate(t, seed).unwrap())
        .collect::<Vec<_>>()
        .into()
}

fn small_suite() -> Arc<[Scenario]> {
    scenarios(&[
        (ScenarioType::StartingLeftTurn, 5),
        (ScenarioType::FollowingLaneWithLead, 5),
        (ScenarioType::StoppingWithLead, 3),
        (ScenarioType::HighMagnitudeSpeed, 2),
    ])
}

/// No early termination: episodes run to the end of their scenario.
fn no_early_termination() -> TerminationConfig {
    TerminationConfig {
        max_deviation_m: None,
        collision: false,
        ..TerminationConfig::default()
    }
}

/// Drives env 0 with nuPlan's LQR (fresh, default parameters) until its first episode
/// ends; returns the ego states (iteration 0..=N) and the episode's CLS.
fn drive_with_lqr(env: &mut VecEnv) -> (Vec<EgoState>, Option<f64>) {
    drive_with(env, &mut LqrTracker::default())
}

/// Drives env 0 with `tracker` until its first episode ends, as [`drive_with_lqr`].
fn drive_with(env: &mut VecEnv, tracker: &mut impl Tracker) -> (Vec<EgoState>, Option<f64>) {
    env.reset(0).unwrap();
    let mut egos = vec![*env.episode(0).ego()];
    loop {
        let scenario = &env.scenarios()[env.scenario_index(0)];
        let ep = env.episode(0);
        let (now, next) = ep.step_times(scenario);
        let command = tracker.track(now, next, ep.ego(), ep.trajectory()).unwrap();
        let view = env.step_commands(&[command]).unwrap();
        let done = view.terminated[0] || view.truncated[0];
        let cls = view.finished.first().and_then(|s| s.cls);
        egos.push(*env.episode(0).ego());
        if done {
            return (egos, cls);
        }
    }
}

#[test]
fn lqr_commands_through_the_env_reproduce_simulate_exactly() {
    for (t, reactive) in [
        (ScenarioType::StartingLeftTurn, false),
        (ScenarioType::FollowingLaneWithLead, true),
    ] {
        let suite = scenarios(&[(t, 5)]);
        let config = EnvConfig {
            order: EpisodeOrder::Sequential,
            termination: no_early_termination(),
            reactive_agents: reactive,
            episode_metrics: true,
            ..EnvConfig::default()
        };
        let mut env = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config).unwrap();
        let (egos, cls) = drive_with_lqr(&mut env);

        let mode = if reactive {
            SimMode::ClosedLoopReactive
        } else {
            SimMode::ClosedLoopNonReactive
        };
        let mut controller = ControllerKind::Lqr
            .build(VehicleModel::default(), ActuatorConfig::default())
            .unwrap();
        let h = simulate(&suite[0], &mut LogReplay, controller.as_mut(), mode).unwrap();
        assert_eq!(egos.len(), h.ego.len(), "{t:?}");
        for (k, (a, b)) in egos.iter().zip(&h.ego).enumerate() {
            assert_eq!(a, b, "{t:?} iteration {k}");
        }
        let score = closed_loop_score(&suite[0], &h).score;
        assert_eq!(cls, Some(score), "{t:?}");
    }
}

/// A residual policy (`action.residual_lqr`) adds its scaled action to the base tracker's
/// command (nuPlan's LQR, or iLQR with `action.base_tracker`), which
/// `observation.lqr_command` shows it: zero actions drive exactly as that tracker does, the
/// observation's last two values are its command for the state and plan, and a constant
/// residual drives as its command plus the scaled value given as commands.
#[test]
fn a_residual_action_is_added_to_the_base_command_it_observes() {
    for base in [BaseTracker::Lqr, BaseTracker::Ilqr, BaseTracker::IlqrLqr] {
        residual_action_on(base);
    }
}

fn residual_action_on(base: BaseTracker) {
    let suite = scenarios(&[(ScenarioType::StartingLeftTurn, 5)]);
    let plain = EnvConfig {
        order: EpisodeOrder::Sequential,
        termination: no_early_termination(),
        ..EnvConfig::default()
    };
    let residual = EnvConfig {
        action: ActionConfig {
            accel_scale: 1.0,
            steering_rate_scale: 0.2,
            residual_lqr: true,
            base_tracker: base,
        },
        observation: ObservationConfig {
            lqr_command: true,
            ..ObservationConfig::default()
        },
        ..plain.clone()
    };
    let n = observation_size(&residual.observation);
    assert_eq!(n, observation_size(&plain.observation) + 2);
    let new_env = |config: &EnvConfig| {
        VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config.clone()).unwrap()
    };
    let (base_egos, _) = drive_with(&mut new_env(&plain), &mut base.build());

    for u in [[0.0f32, 0.0], [0.5, -0.25]] {
        let mut env = new_env(&residual);
        let mut reference = new_env(&plain);
        reference.reset(0).unwrap();
        let mut tracker = base.build();
        let mut obs = env.reset(0).unwrap().obs.to_vec();
        let mut egos = vec![*env.episode(0).ego()];
        loop {
            let ep = env.episode(0);
            let (now, next) = ep.step_times(&suite[0]);
            let c = tracker.track(now, next, ep.ego(), ep.trajectory()).unwrap();
            assert_eq!(
                obs[n - 2..],
                [c.accel as f32, c.steering_rate as f32],
                "{base:?}"
            );
            let v = env.step(&u).unwrap();
            let done = v.terminated[0] || v.truncated[0];
            obs = v.obs.to_vec();
            let command = Command::new(
                c.accel + f64::from(u[0]) * 1.0,
                c.steering_rate + f64::from(u[1]) * 0.2,
            );
            reference.step_commands(&[command]).unwrap();
            egos.push(*env.episode(0).ego());
            assert_eq!(reference.episode(0).ego(), env.episode(0).ego(), "{base:?}");
            if done {
                break;
            }
        }
        if u == [0.0, 0.0] {
            assert_eq!(egos, base_egos, "{base:?}");
        } else {
            // the residual moved the ego: 0.5 m/s^2 more than the base for the whole run;
            // iLQR's feedback pulls the ego back to the plan's timing harder than LQR's (it
            // ends 0.62 m away where LQR ends over 1 m away; the split base's acceleration
            // is iLQR's)
            let (a, b) = (egos.last().unwrap(), base_egos.last().unwrap());
            let moved = match base {
                BaseTracker::Lqr => 1.0,
                BaseTracker::Ilqr | BaseTracker::IlqrLqr => 0.5,
            };
            assert!((a.x - b.x).hypot(a.y - b.y) > moved, "{base:?} {a:?} {b:?}");
        }
    }
}

/// Log replay shifted 0.5 m to the left of the log: plans that are not the expert's path.
struct ShiftedReplay;

impl Planner for ShiftedReplay {
    fn name(&self) -> &str {
        "shifted-log-replay"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        LogReplay.plan(input, out)?;
        let states: Vec<EgoState> = out
            .states()
            .iter()
            .map(|s| EgoState {
                x: s.x - 0.5 * s.heading.sin(),
                y: s.y + 0.5 * s.heading.cos(),
                ..*s
            })
            .collect();
        out.assign(&states).map_err(|source| PlanError::Trajectory {
            planner: self.name().to_owned(),
            source,
        })
    }
}

/// With `reward.tracking_target: expert` the tracking term pays exp(-15 d) for the distance
/// d to the logged ego at the step's next frame, not to the plan: behind a planner whose
/// plans run 0.5 m beside the log, the two targets give different terms, each as computed
/// by hand. The expert target refuses a tracking horizon above 1.
#[test]
fn the_expert_target_pays_for_the_distance_to_the_log() {
    let suite = scenarios(&[(ScenarioType::StartingLeftTurn, 5)]);
    let shifted = || {
        EnvPlanner::PerEpisode(Arc::new(|_: &Scenario| {
            Box::new(ShiftedReplay) as Box<dyn Planner>
        }))
    };
    for target in [TrackingTarget::Plan, TrackingTarget::Expert] {
        let config = EnvConfig {
            order: EpisodeOrder::Sequential,
            termination: no_early_termination(),
            reward: RewardWeights {
                tracking_target: target,
                ..RewardWeights::default()
            },
            ..EnvConfig::default()
        };
        let mut env = VecEnv::new(suite.clone(), shifted(), 1, config).unwrap();
        env.reset(0).unwrap();
        let mut sums = [0.0f64; 2];
        for _ in 0..30 {
            let ep = env.episode(0);
            let frame = ep.frame();
            let (_, next) = ep.step_times(&suite[0]);
            let plan = ep.trajectory().pose_at(next).unwrap();
            env.step(&[0.1, 0.02]).unwrap();
            let ego = *env.episode(0).ego();
            let log = suite[0].ego[frame + 1];
            let to_log = (-15.0 * (ego.x - log.x).hypot(ego.y - log.y)).exp();
            let to_plan = (-15.0 * (ego.x - plan.x).hypot(ego.y - plan.y)).exp();
            let want = match target {
                TrackingTarget::Plan => to_plan,
                TrackingTarget::Expert => to_log,
            };
            let got = f64::from(env.reward_terms().unwrap()[0]);
            assert!((got - want).abs() < 1e-6, "{target:?}: {got} vs {want}");
            sums[0] += to_log;
            sums[1] += to_plan;
        }
        // the two targets are far apart: 0.5 m is a factor exp(-7.5) in the term
        assert!((sums[0] - sums[1]).abs() > 1.0, "{sums:?}");
    }
    let bad = EnvConfig {
        reward: RewardWeights {
            tracking_target: TrackingTarget::Expert,
            tracking_horizon: 4,
            ..RewardWeights::default()
        },
        ..EnvConfig::default()
    };
    let e = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, bad)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("reward.tracking_horizon") && e.contains("expert"),
        "{e}"
    );
}

/// Runs `steps` steps of pseudo-random actions and returns everything the env returned.
fn rollout(env: &mut VecEnv, seed: u64, steps: usize) -> Vec<u64> {
    let n = env.num_envs();
    let mut out = Vec::new();
    let record = |out: &mut Vec<u64>, obs: &[f32], rew: &[f32], term: &[bool], trunc: &[bool]| {
        out.extend(obs.iter().map(|v| u64::from(v.to_bits())));
        out.extend(rew.iter().map(|v| u64::from(v.to_bits())));
        out.extend(
            term.iter()
                .zip(trunc)
                .map(|(&a, &b)| u64::from(a) * 2 + u64::from(b)),
        );
    };
    let v = env.reset(seed).unwrap();
    record(&mut out, v.obs, v.reward, v.terminated, v.truncated);
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut actions = vec![0.0f32; 2 * n];
    for _ in 0..steps {
        for a in actions.iter_mut() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            *a = (x % 2001) as f32 / 1000.0 - 1.0;
        }
        let v = env.step(&actions).unwrap();
        record(&mut out, v.obs, v.reward, v.terminated, v.truncated);
        out.extend(v.finished.iter().map(|s| s.scenario as u64));
    }
    out
}

fn busy_config(autoreset: AutoresetMode) -> EnvConfig {
    EnvConfig {
        autoreset,
        random_start: true,
        perturbation: Some(Perturbation::default()),
        termination: TerminationConfig {
            max_deviation_m: Some(1.5),
            ..TerminationConfig::default()
        },
        observation: ObservationConfig {
            agents: 4,
            lane_points: 3,
            ..ObservationConfig::default()
        },
        ..EnvConfig::default()
    }
}

#[test]
fn same_seed_same_episodes_on_one_and_two_threads() {
    let suite = small_suite();
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let config = busy_config(AutoresetMode::SameStep);
            let mut env = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 48, config).unwrap();
            rollout(&mut env, seed, 120)
        })
    };
    let one = run(1, 7);
    assert_eq!(one, run(2, 7));
    assert_ne!(one, run(2, 8), "another seed draws other episodes");
}

#[test]
fn next_step_autoreset_returns_the_final_then_the_reset_observation() {
    let suite = scenarios(&[(ScenarioType::FollowingLaneWithLead, 5)]);
    let config = EnvConfig {
        order: EpisodeOrder::Sequential,
        termination: no_early_termination(),
        ..EnvConfig::default()
    };
    let mut env = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config).unwrap();
    let first = env.reset(3).unwrap().obs.to_vec();
    let steps = suite[0].iterations;
    for k in 1..=steps {
        let v = env.step(&[0.1, 0.0]).unwrap();
        let done = v.terminated[0] || v.truncated[0];
        assert_eq!(done, k == steps, "step {k}");
        if done {
            assert!(v.truncated[0] && !v.terminated[0]);
            assert_eq!(
                v.obs, v.final_obs,
                "the done step returns the final observation"
            );
            assert_eq!(v.finished.len(), 1);
            let s = &v.finished[0];
            assert_eq!((s.length, s.reason), (steps, DoneReason::EndOfScenario));
            let sum: f64 = s.terms.iter().sum();
            assert!((sum - s.episode_return).abs() < 1e-9);
        }
    }
    // the next step ignores the action and returns the new episode's first observation
    let v = env.step(&[-1.0, 1.0]).unwrap();
    assert_eq!(
        (v.reward[0], v.terminated[0], v.truncated[0]),
        (0.0, false, false)
    );
    assert!(v.finished.is_empty());
    assert_eq!(v.obs, first.as_slice());
}

#[test]
fn same_step_autoreset_returns_the_reset_observation_at_once() {
    let suite = scenarios(&[(ScenarioType::StoppingWithLead, 3)]);
    let make = |autoreset| {
        let config = EnvConfig {
            autoreset,
            order: EpisodeOrder::Sequential,
            termination: no_early_termination(),
            ..EnvConfig::default()
        };
        VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config).unwrap()
    };
    let (mut next, mut same) = (make(AutoresetMode::NextStep), make(AutoresetMode::SameStep));
    let first = same.reset(1).unwrap().obs.to_vec();
    next.reset(1).unwrap();
    for k in 1..=suite[0].iterations {
        let a = next.step(&[0.2, -0.05]).unwrap();
        let (a_obs, a_final, a_trunc) = (a.obs.to_vec(), a.final_obs.to_vec(), a.truncated[0]);
        let b = same.step(&[0.2, -0.05]).unwrap();
        assert_eq!(a_trunc, b.truncated[0], "step {k}");
        if a_trunc {
            assert_eq!(b.final_obs, a_final.as_slice());
            assert_eq!(b.obs, first.as_slice());
        } else {
            assert_eq!(b.obs, a_obs.as_slice(), "step {k}");
        }
    }
}

#[test]
fn bad_actions_are_rejected_naming_the_env() {
    let mut env = VecEnv::new(
        small_suite(),
        EnvPlanner::log_replay(),
        3,
        EnvConfig::default(),
    )
    .unwrap();
    assert_eq!(env.step(&[0.0; 6]).unwrap_err(), RlError::NotReset);
    env.reset(0).unwrap();
    let e = env.step(&[0.0, 0.0, 0.5, 0.5, 0.0, f32::NAN]).unwrap_err();
    assert!(matches!(
        e,
        RlError::NonFiniteAction {
            env: 2,
            component: 1,
            ..
        }
    ));
    assert!(e.to_string().contains("env 2"), "{e}");
    let e = env.step(&[0.0; 5]).unwrap_err();
    assert!(e.to_string().contains("expected 6 values"), "{e}");
    let e = env
        .step_commands(&[Command::new(f64::INFINITY, 0.0); 3])
        .unwrap_err();
    assert!(
        e.to_string().contains("env 0, component 0 (acceleration)"),
        "{e}"
    );
    // out-of-range actions are clipped: 7 acts like 1
    let clipped = |a: f32| {
        let mut env = VecEnv::new(
            small_suite(),
            EnvPlanner::log_replay(),
            1,
            EnvConfig::default(),
        )
        .unwrap();
        env.reset(0).unwrap();
        env.step(&[a, -a]).unwrap().obs.to_vec()
    };
    assert_eq!(clipped(7.0), clipped(1.0));
    // a bad config names its field
    let config = EnvConfig {
        vehicle_model: "hovercraft".into(),
        ..EnvConfig::default()
    };
    let e = VecEnv::new(small_suite(), EnvPlanner::log_replay(), 1, config)
        .err()
        .unwrap();
    assert!(e.to_string().contains("`vehicle_model`") && e.to_string().contains("hovercraft"));
    // the number of envs is bounded before anything is allocated for them
    for n in [0, MAX_NUM_ENVS + 1, usize::MAX] {
        let e = VecEnv::new(
            small_suite(),
            EnvPlanner::log_replay(),
            n,
            EnvConfig::default(),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("`num_envs`") && e.contains(&format!("is {n}, expected 1 to 65536")),
            "{e}"
        );
    }
}

#[test]
fn observation_layout_and_first_row() {
    let suite = scenarios(&[(ScenarioType::HighMagnitudeSpeed, 2)]);
    let config = EnvConfig {
        observation: ObservationConfig {
            agents: 4,
            lane_points: 5,
            ..ObservationConfig::default()
        },
        ..EnvConfig::default()
    };
    let size = observation_size(&config.observation);
    assert_eq!(size, 14 * 5 + 4 + 2 + 4 * 9 + 5 * 3);
    let mut env = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config).unwrap();
    assert_eq!(env.observation_size(), size);
    let obs = env.reset(0).unwrap().obs.to_vec();
    let s = &suite[0];
    let (e0, e1) = (s.ego[s.history_frames], s.ego[s.history_frames + 1]);
    // plan point 0 is the logged pose 0.1 s ahead, in the ego frame
    let (x, y) = e0.rear_axle().to_local(e1.x, e1.y);
    assert!((f64::from(obs[0]) - x).abs() < 1e-4 && (f64::from(obs[1]) - y).abs() < 1e-4);
    assert!(x > 0.9 * e0.vx * 0.1, "ahead of the ego: {x}");
    assert!((f64::from(obs[4]) - e1.vx).abs() < 1e-4);
    // the ego block and the zero previous action
    let ego = &obs[70..76];
    assert!((f64::from(ego[0]) - e0.vx).abs() < 1e-4);
    assert_eq!(&ego[4..], &[0.0, 0.0]);
    // lane points lie ahead, every 2 m along the lane
    let lane = &obs[76 + 36..];
    for (i, p) in lane.chunks(3).enumerate() {
        assert_eq!(p[2], 1.0, "lane point {i} present");
        let expected = 2.0 * (i + 1) as f32;
        assert!(
            (p[0].hypot(p[1]) - expected).abs() < 0.5,
            "lane point {i}: {p:?}"
        );
    }
}

/// Log replay behind the batch interface, to check the batched path.
struct BatchedLogReplay;

impl BatchPlanner for BatchedLogReplay {
    fn name(&self) -> &str {
        "batched-log-replay"
    }

    fn plan_batch(
        &mut self,
        inputs: &[PlannerInput<'_>],
        outs: &mut [&mut Trajectory],
    ) -> Result<(), PlanError> {
        for (input, out) in inputs.iter().zip(outs.iter_mut()) {
            LogReplay.plan(input, out)?;
        }
        Ok(())
    }
}

#[test]
fn a_batched_planner_gives_the_same_episodes() {
    let suite = small_suite();
    for autoreset in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
        let config = busy_config(autoreset);
        let mut per =
            VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 20, config.clone()).unwrap();
        let mut batched = VecEnv::new(
            suite.clone(),
            EnvPlanner::Batched(Box::new(BatchedLogReplay)),
            20,
            config,
        )
        .unwrap();
        assert_eq!(rollout(&mut per, 3, 150), rollout(&mut batched, 3, 150));
    }
}

#[test]
fn reward_terms_are_reported_per_step_and_sum_to_the_reward() {
    let mut env = VecEnv::new(
        small_suite(),
        EnvPlanner::log_replay(),
        4,
        busy_config(AutoresetMode::SameStep),
    )
    .unwrap();
    env.reset(0).unwrap();
    let mut ended = 0;
    for _ in 0..200 {
        let v = env
            .step(&[0.3, 0.1, -0.2, 0.0, 0.0, 0.0, 1.0, -1.0])
            .unwrap();
        let rewards = v.reward.to_vec();
        ended += v.finished.len();
        for (i, r) in rewards.iter().enumerate() {
            let terms = &env.reward_terms().unwrap()[i * REWARD_TERMS..(i + 1) * REWARD_TERMS];
            let sum: f32 = terms.iter().sum();
            assert!((sum - r).abs() < 1e-5, "env {i}: {terms:?} vs {r}");
            assert!(
                terms[0] >= 0.0 && terms[0] <= 1.0,
                "tracking term in [0, 1]"
            );
        }
    }
    assert!(ended > 0, "the full-throttle env must leave its plan");
}

#[test]
fn masked_reset_restarts_only_the_masked_envs() {
    let mut env = VecEnv::new(
        small_suite(),
        EnvPlanner::log_replay(),
        3,
        EnvConfig::default(),
    )
    .unwrap();
    env.reset(0).unwrap();
    for _ in 0..5 {
        env.step(&[0.1; 6]).unwrap();
    }
    let before: Vec<usize> = (0..3).map(|i| env.episode(i).iteration()).collect();
    assert_eq!(before, [5, 5, 5]);
    env.reset_envs(Some(1), Some(&[false, true, false]))
        .unwrap();
    let after: Vec<usize> = (0..3).map(|i| env.episode(i).iteration()).collect();
    assert_eq!(after, [5, 0, 5]);
    let e = env.reset_envs(None, Some(&[true])).err().unwrap();
    assert!(e.to_string().contains("reset_mask"), "{e}");
}

/// Termination only where the issue asks for it: off road, with a penalty.
fn off_road_config() -> EnvConfig {
    let mut config = EnvConfig {
        termination: TerminationConfig {
            max_deviation_m: None,
            collision: false,
            off_road: true,
            ..TerminationConfig::default()
        },
        ..EnvConfig::default()
    };
    config.reward.termination = -5.0;
    config
}

#[test]
fn leaving_the_road_terminates_with_the_penalty_and_a_legal_drive_does_not() {
    let suite = scenarios(&[(ScenarioType::FollowingLaneWithLead, 5)]);
    let mut env = VecEnv::new(
        suite.clone(),
        EnvPlanner::log_replay(),
        1,
        off_road_config(),
    )
    .unwrap();
    env.reset(0).unwrap();
    // full steering to the right: off the road within the scenario
    let mut ended = None;
    for _ in 0..150 {
        let v = env.step(&[0.2, -1.0]).unwrap();
        if v.terminated[0] || v.truncated[0] {
            ended = Some((v.terminated[0], v.finished[0].reason, v.finished[0].terms));
            let terms = &env.reward_terms().unwrap()[..REWARD_TERMS];
            assert_eq!(terms[7], -5.0, "the termination term at the last step");
            break;
        }
        assert_eq!(
            env.reward_terms().unwrap()[7],
            0.0,
            "no penalty before the end"
        );
    }
    let (terminated, reason, terms) = ended.expect("full steering must leave the road");
    assert!(terminated);
    assert_eq!(reason, DoneReason::OffRoad);
    assert_eq!(terms[7], -5.0, "the penalty is paid once");

    // the same scenario driven by LQR along the log stays on the road to its end
    let mut env = VecEnv::new(suite, EnvPlanner::log_replay(), 1, off_road_config()).unwrap();
    let mut lqr = LqrTracker::default();
    env.reset(0).unwrap();
    loop {
        let scenario = &env.scenarios()[env.scenario_index(0)];
        let ep = env.episode(0);
        let (now, next) = ep.step_times(scenario);
        let command = lqr.track(now, next, ep.ego(), ep.trajectory()).unwrap();
        let v = env.step_commands(&[command]).unwrap();
        if let Some(s) = v.finished.first() {
            assert_eq!(s.reason, DoneReason::EndOfScenario);
            assert!(!v.terminated[0]);
            assert_eq!(s.terms[7], 0.0);
            break;
        }
    }
}

#[test]
fn behind_log_replay_every_tracking_horizon_pays_the_papers_tracking_term() {
    // log replay's plans made at consecutive steps are the same log, so every held plan
    // predicts the same position for a time: the mean over H plans is the paper's term
    let run = |horizon: usize| {
        let mut config = busy_config(AutoresetMode::SameStep);
        config.reward.tracking_horizon = horizon;
        let mut env = VecEnv::new(small_suite(), EnvPlanner::log_replay(), 4, config).unwrap();
        env.reset(3).unwrap();
        let mut rewards = Vec::new();
        let mut ends = Vec::new();
        for step in 0..150 {
            let a = 0.3 * ((step % 7) as f32 / 3.0 - 1.0);
            let v = env.step(&[a, 0.1, -a, 0.0, 0.0, -0.1, a, a]).unwrap();
            rewards.extend_from_slice(v.reward);
            ends.extend(v.finished.iter().map(|s| (s.env, s.scenario, s.length)));
        }
        (rewards, ends)
    };
    let (paper, paper_ends) = run(1);
    assert!(
        !paper_ends.is_empty(),
        "episodes end and restart within the run"
    );
    for horizon in [5, 20] {
        let (rewards, ends) = run(horizon);
        assert_eq!(ends, paper_ends, "horizon {horizon}");
        for (k, (a, b)) in rewards.iter().zip(&paper).enumerate() {
            assert!(
                (a - b).abs() < 1e-6,
                "horizon {horizon}, reward {k}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn bad_reward_and_action_settings_name_their_field() {
    let check = |edit: &dyn Fn(&mut EnvConfig), field: &str| {
        let mut config = EnvConfig::default();
        edit(&mut config);
        let err = VecEnv::new(small_suite(), EnvPlanner::log_replay(), 1, config)
            .err()
            .expect("a bad config is refused");
        assert!(
            matches!(&err, RlError::Config { field: f, .. } if *f == field),
            "{err}"
        );
        assert!(err.to_string().contains(field), "{err}");
    };
    check(
        &|c| c.reward.tracking_horizon = 0,
        "reward.tracking_horizon",
    );
    check(
        &|c| c.reward.tracking_horizon = 21,
        "reward.tracking_horizon",
    );
    check(&|c| c.reward.comfort = f64::NAN, "reward.comfort");
    check(
        &|c| c.reward.termination = f64::INFINITY,
        "reward.termination",
    );
    // iLQR as the base of a policy that neither adds nor observes a base command
    check(
        &|c| c.action.base_tracker = BaseTracker::Ilqr,
        "action.base_tracker",
    );
}

#[test]
fn plan_noise_shifts_each_plan_afresh_and_stays_deterministic() {
    // one env, the same actions: the noiseless and the noisy env drive the same ego, and
    // the first plan sample (0.1 s ahead) differs by the lateral draw of each step's plan
    let suite = scenarios(&[(ScenarioType::FollowingLaneWithLead, 5)]);
    let config = |noise: Option<PlanNoise>| EnvConfig {
        order: EpisodeOrder::Sequential,
        termination: no_early_termination(),
        plan_noise: noise,
        ..EnvConfig::default()
    };
    let noise = PlanNoise {
        longitudinal_m: 0.0,
        lateral_m: 0.2,
        rotation_rad: 0.0,
        heading_rad: 0.0,
        speed_ratio: 0.0,
        clean_targets: false,
    };
    let mut clean = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config(None)).unwrap();
    let mut noisy = VecEnv::new(
        suite.clone(),
        EnvPlanner::log_replay(),
        1,
        config(Some(noise)),
    )
    .unwrap();
    let (a, b) = (
        clean.reset(1).unwrap().obs.to_vec(),
        noisy.reset(1).unwrap().obs.to_vec(),
    );
    let mut lateral = vec![b[1] - a[1]];
    let mut longitudinal = vec![b[0] - a[0]];
    for _ in 0..100 {
        let a = clean.step(&[0.1, 0.0]).unwrap().obs.to_vec();
        let b = noisy.step(&[0.1, 0.0]).unwrap().obs.to_vec();
        assert_eq!(clean.episode(0).ego(), noisy.episode(0).ego());
        lateral.push(b[1] - a[1]);
        longitudinal.push(b[0] - a[0]);
    }
    let rms = |v: &[f32]| (v.iter().map(|x| x * x).sum::<f32>() / v.len() as f32).sqrt();
    // 101 draws of a 0.2 m normal (clipped at 3 sigma: 0.197 m), each plan its own
    assert!((0.15..0.25).contains(&rms(&lateral)), "{}", rms(&lateral));
    assert!(
        lateral.windows(2).all(|w| w[0] != w[1]),
        "a fresh draw per plan"
    );
    assert!(rms(&longitudinal) < 0.02, "{}", rms(&longitudinal));

    // with the busy config's random starts and perturbations: the same on 1 and 2 threads
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut config = busy_config(AutoresetMode::SameStep);
            config.plan_noise = Some(PlanNoise::default());
            let mut env = VecEnv::new(small_suite(), EnvPlanner::log_replay(), 32, config).unwrap();
            rollout(&mut env, 5, 80)
        })
    };
    assert_eq!(run(1), run(2));

    let mut bad = config(Some(PlanNoise {
        speed_ratio: 0.3,
        ..noise
    }));
    let err = VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, bad.clone())
        .err()
        .expect("refused");
    assert!(err.to_string().contains("plan_noise.speed_ratio"), "{err}");
    bad.plan_noise = Some(PlanNoise {
        lateral_m: -0.1,
        ..noise
    });
    let err = VecEnv::new(suite, EnvPlanner::log_replay(), 1, bad)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("plan_noise.lateral_m"), "{err}");
}

#[test]
fn the_previous_plan_block_repeats_the_plan_before() {
    let plain = ObservationConfig::default();
    let with_previous = ObservationConfig {
        previous_plan: true,
        ..ObservationConfig::default()
    };
    let block = 5 * plain.plan_times_s.len();
    assert_eq!(
        observation_size(&with_previous),
        observation_size(&plain) + block
    );
    // earlier checkpoints' layout names do not change
    assert!(!gapsim_env::rl::observation_layout(&plain).contains("previous_plan"));
    assert!(gapsim_env::rl::observation_layout(&with_previous).contains("\"previous_plan\":true"));

    // with lateral plan noise, step k's previous block is step k-1's current block seen
    // from the new ego: it matches the plan the env showed one step earlier
    let suite = scenarios(&[(ScenarioType::FollowingLaneWithLead, 5)]);
    let config = EnvConfig {
        order: EpisodeOrder::Sequential,
        termination: no_early_termination(),
        observation: with_previous,
        plan_noise: Some(PlanNoise {
            lateral_m: 0.3,
            longitudinal_m: 0.0,
            rotation_rad: 0.0,
            heading_rad: 0.0,
            speed_ratio: 0.0,
            clean_targets: false,
        }),
        ..EnvConfig::default()
    };
    let mut env = VecEnv::new(suite, EnvPlanner::log_replay(), 1, config).unwrap();
    let first = env.reset(2).unwrap().obs.to_vec();
    assert_eq!(first[..block], first[block..2 * block]);
    let mut prev_lateral = first[1 + 5]; // 0.2 s ahead of the reset plan
    for _ in 0..40 {
        let obs = env.step(&[0.0, 0.0]).unwrap().obs.to_vec();
        // the previous plan's 0.1 s sample is its 0.2 s sample of one step earlier; the ego
        // moved on along the log (zero actions from the logged start: about the same
        // heading), so the lateral offsets agree to a few centimetres
        assert!(
            (obs[block + 1] - prev_lateral).abs() < 0.05,
            "{} vs {}",
            obs[block + 1],
            prev_lateral
        );
        prev_lateral = obs[1 + 5];
    }
}

#[test]
fn default_plan_noise_disagrees_from_plan_to_plan_as_plantf_does() {
    use gapsim_env::sim::{PlanConsistency, SimulationHistory};
    // behind log replay with the default noise, consecutive plans disagree by about what
    // consecutive refine20-s2 PlanTF plans did behind LQR (RMS at 0.1 s / 4 s ahead:
    // longitudinal 0.077 / 0.477 m, lateral 0.034 / 0.217 m, heading 0.034 / 0.039 rad)
    let suite = scenarios(&[
        (ScenarioType::HighMagnitudeSpeed, 2),
        (ScenarioType::FollowingLaneWithLead, 5),
    ]);
    let config = EnvConfig {
        order: EpisodeOrder::Sequential,
        termination: no_early_termination(),
        plan_noise: Some(PlanNoise::default()),
        ..EnvConfig::default()
    };
    let mut total = PlanConsistency::default();
    for env_index in 0..2 {
        let mut env =
            VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 2, config.clone()).unwrap();
        env.reset(4).unwrap();
        let mut plans = vec![env.episode(env_index).trajectory().clone()];
        for _ in 0..100 {
            env.step_commands(&[Command::default(); 2]).unwrap();
            plans.push(env.episode(env_index).trajectory().clone());
        }
        total.merge(&PlanConsistency::of_run(&SimulationHistory {
            plans,
            ..SimulationHistory::default()
        }));
    }
    let report = total.report();
    let (near, far) = (report[0], report[4]);
    assert_eq!((near.lookahead_s, far.lookahead_s), (0.1, 4.0));
    let within = |got: f64, want: f64| (got / want - 1.0).abs() < 0.35;
    for (got, want) in [
        (near.longitudinal_m, 0.077),
        (near.lateral_m, 0.034),
        (near.heading_rad, 0.034),
        (far.heading_rad, 0.039),
    ] {
        assert!(within(got, want), "{got} vs PlanTF's {want}: {report:?}");
    }
    // the far errors grow with the distance driven in 4 s (these scenarios are faster
    // than the suite's average): the same order as PlanTF's
    assert!((0.2..1.0).contains(&far.longitudinal_m), "{far:?}");
    assert!((0.1..0.5).contains(&far.lateral_m), "{far:?}");
}

#[test]
fn clean_targets_pay_the_plans_before_their_noise() {
    // behind log replay, with the same actions: the noisy env with clean targets pays
    // exactly the noiseless env's rewards while it observes other plans; with perturbed
    // targets it pays less
    let suite = scenarios(&[(ScenarioType::StartingLeftTurn, 5)]);
    let config = |noise: Option<PlanNoise>| {
        let mut c = EnvConfig {
            order: EpisodeOrder::Sequential,
            termination: no_early_termination(),
            plan_noise: noise,
            ..EnvConfig::default()
        };
        c.reward.tracking_horizon = 5;
        c
    };
    let drive = |noise: Option<PlanNoise>| {
        let mut env =
            VecEnv::new(suite.clone(), EnvPlanner::log_replay(), 1, config(noise)).unwrap();
        let mut obs = env.reset(6).unwrap().obs.to_vec();
        let mut rewards = Vec::new();
        for k in 0..80 {
            let v = env.step(&[0.05 * ((k % 5) as f32 - 2.0), 0.0]).unwrap();
            rewards.push(v.reward[0]);
            obs.extend_from_slice(v.obs);
        }
        (rewards, obs)
    };
    let noisy = PlanNoise {
        lateral_m: 0.2,
        ..PlanNoise::default()
    };
    let (plain, plain_obs) = drive(None);
    let (clean, clean_obs) = drive(Some(PlanNoise {
        clean_targets: true,
        ..noisy
    }));
    let (perturbed, _) = drive(Some(noisy));
    assert_eq!(clean, plain);
    assert_ne!(
        clean_obs, plain_obs,
        "the observation shows the noisy plans"
    );
    let sum = |r: &[f32]| r.iter().sum::<f32>();
    assert!(
        sum(&perturbed) < sum(&plain) - 1.0,
        "{} vs {}",
        sum(&perturbed),
        sum(&plain)
    );
}

/// The env configs committed in configs/adapter (the adapter variants of docs/rl-adapter.md,
/// read by `gapsim train-adapter --env`) are valid env configs that hold what their names
/// say: all are residual policies on LQR (`rilqr` on iLQR, `rsplit` on iLQR's acceleration
/// with LQR's steering rate) observing its command and the
/// previous plan; `residual` is paid for the plans' positions over 10 steps with
/// PlanTF-sized plan noise, the others for the expert's path (no plan noise), the `rsafe`
/// ones with off-road termination, a termination penalty and the continuous comfort penalty.
#[test]
fn committed_adapter_configs_are_valid_and_hold_their_variant() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/adapter");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let config: EnvConfig = serde_json::from_str(&text)
            .unwrap_or_else(|e| panic!("{}: not an env config: {e}", path.display()));
        config
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        assert!(config.action.residual_lqr, "{name}");
        assert_eq!(config.action.accel_scale, 1.0, "{name}");
        assert_eq!(config.action.steering_rate_scale, 0.2, "{name}");
        assert!(config.observation.lqr_command, "{name}");
        assert!(config.observation.previous_plan, "{name}");
        // every variant but `residual` is trained behind PlanTF, paid for the expert's path
        let expert = name != "residual";
        let target = config.reward.tracking_target;
        assert_eq!(target == TrackingTarget::Expert, expert, "{name}");
        assert_eq!(config.plan_noise.is_some(), !expert, "{name}");
        let horizon = if expert { 1 } else { 10 };
        assert_eq!(config.reward.tracking_horizon, horizon, "{name}");
        // the `rsafe` variants add what the CLS multipliers score: leaving the road ends the
        // episode, and ending it (off road, at-fault collision, 4 m from the expert) costs
        let safe = name.starts_with("rsafe");
        assert_eq!(config.termination.off_road, safe, "{name}");
        let (termination, comfort) = if safe { (-10.0, -0.5) } else { (0.0, 0.0) };
        assert_eq!(config.reward.termination, termination, "{name}");
        assert_eq!(config.reward.comfort, comfort, "{name}");
        let scale = if name == "rsafe-wide" { 3.0 } else { 15.0 };
        assert_eq!(config.reward.tracking_scale, scale, "{name}");
        // `rilqr` is `rexpert` on iLQR's command instead of LQR's, `rsplit` on iLQR's
        // acceleration and LQR's steering rate
        let base = match name.as_str() {
            "rilqr" => BaseTracker::Ilqr,
            "rsplit" => BaseTracker::IlqrLqr,
            _ => BaseTracker::Lqr,
        };
        assert_eq!(config.action.base_tracker, base, "{name}");
        names.push(name);
    }
    names.sort();
    assert_eq!(
        names,
        [
            "residual",
            "rexpert",
            "rilqr",
            "rsafe",
            "rsafe-wide",
            "rsplit"
        ]
    );
}
