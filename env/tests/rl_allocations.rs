//! The vectorized environment's step allocates nothing once warm, resets included (log
//! replay planner, log agents, no recording; also with the residual LQR action, plan noise,
//! the previous plan and a tracking horizon). Counted with a global allocator wrapper; this
//! file holds a single test so that nothing else allocates concurrently. Fewer than 16
//! envs step on the calling thread; 64 envs step on a rayon pool of 2 threads, called from
//! one of its workers (from outside a pool, rayon's global job queue allocates a block
//! every 63 calls, which is rayon's and is not counted here).

use gapsim_env::rl::{
    ActionConfig, AutoresetMode, EnvConfig, EnvPlanner, ObservationConfig, Perturbation, PlanNoise,
    RewardWeights, TerminationConfig, VecEnv, VectorEnv,
};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};

use gapsim_alloc_count::{allocations, Counting};
use std::sync::Arc;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn env_step_allocates_nothing_after_warm_up() {
    let suite: Arc<[Scenario]> = [
        (ScenarioType::StartingLeftTurn, 5),
        (ScenarioType::NearMultipleVehicles, 1),
        (ScenarioType::StoppingWithLead, 3),
    ]
    .iter()
    .map(|&(t, seed)| generate(t, seed).unwrap())
    .collect::<Vec<_>>()
    .into();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    // every worker has started (a starting thread allocates) before anything is counted
    pool.broadcast(|_| ());
    for (autoreset, variant) in [
        (AutoresetMode::NextStep, false),
        (AutoresetMode::SameStep, false),
        (AutoresetMode::SameStep, true),
    ] {
        let mut config = EnvConfig {
            autoreset,
            random_start: true,
            perturbation: Some(Perturbation::default()),
            termination: TerminationConfig {
                max_deviation_m: Some(1.0),
                ..TerminationConfig::default()
            },
            observation: ObservationConfig {
                agents: 8,
                lane_points: 4,
                ..ObservationConfig::default()
            },
            ..EnvConfig::default()
        };
        if variant {
            config.action = ActionConfig {
                residual_lqr: true,
                ..ActionConfig::default()
            };
            config.observation.lqr_command = true;
            config.observation.previous_plan = true;
            config.plan_noise = Some(PlanNoise::default());
            config.reward = RewardWeights {
                tracking_horizon: 10,
                ..RewardWeights::default()
            };
        }
        for num_envs in [4, 64] {
            let mut env = VecEnv::new(
                suite.clone(),
                EnvPlanner::log_replay(),
                num_envs,
                config.clone(),
            )
            .unwrap();
            env.reset(0).unwrap();
            let pattern = [0.4f32, 0.1, -0.3, 0.0, 0.0, -0.2, 1.0, 1.0];
            let actions: Vec<f32> = pattern.iter().copied().cycle().take(2 * num_envs).collect();
            let (allocations, episodes) = pool.install(|| {
                let mut episodes = 0;
                for _ in 0..100 {
                    episodes += env.step(&actions).unwrap().finished.len();
                }
                let before = allocations();
                for _ in 0..600 {
                    episodes += env.step(&actions).unwrap().finished.len();
                }
                (allocations() - before, episodes)
            });
            assert_eq!(
                allocations, 0,
                "{autoreset:?}, {num_envs} envs, variant {variant}"
            );
            assert!(
                episodes > 5 * num_envs,
                "resets are part of the measurement: {episodes} with {num_envs} envs"
            );
        }
    }
}
