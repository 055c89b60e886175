//! The RL adapter as a tracker: a checkpoint driving `simulate` reproduces the policy
//! driving the training env exactly, and checkpoints that cannot drive as a tracker are
//! refused with errors that say why.

use gapsim_adapter::tracker::ENV_CONFIG_KEY;
use gapsim_adapter::{AdapterCheckpoint, AdapterError, PpoConfig, Trainer};
use gapsim_env::dynamics::KinematicBicycle;
use gapsim_env::planner::{LogReplay, PlanError, Planner, PlannerInput};
use gapsim_env::rl::{
    observation_layout, observation_size, AutoresetMode, BaseTracker, EnvConfig, EnvPlanner,
    EpisodeOrder, ObservationConfig, Perturbation, TerminationConfig, VecEnv, VectorEnv,
};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{simulate, SimMode};
use gapsim_env::state::EgoState;
use gapsim_env::tracker::TwoStageController;
use gapsim_env::trajectory::Trajectory;
use std::path::Path;
use std::sync::Arc;

fn small_ppo() -> PpoConfig {
    PpoConfig {
        total_steps: 1_000,
        num_steps: 16,
        num_minibatches: 2,
        update_epochs: 2,
        hidden: vec![16, 16],
        seed: 3,
        ..PpoConfig::default()
    }
}

/// Trains two updates on `scenarios` and saves the checkpoint with `meta`.
fn trained(
    scenarios: &Arc<[Scenario]>,
    config: &EnvConfig,
    path: &Path,
    meta: serde_json::Value,
) -> Trainer {
    let mut trainer = Trainer::new(small_ppo(), observation_size(&config.observation), 2).unwrap();
    let mut env = VecEnv::new(
        scenarios.clone(),
        EnvPlanner::log_replay(),
        4,
        config.clone(),
    )
    .unwrap();
    for _ in 0..2 {
        trainer.update(&mut env).unwrap();
    }
    trainer
        .save(path, &observation_layout(&config.observation), &meta)
        .unwrap();
    trainer
}

fn training_config() -> EnvConfig {
    EnvConfig {
        autoreset: AutoresetMode::SameStep,
        random_start: true,
        perturbation: Some(Perturbation::default()),
        ..EnvConfig::default()
    }
}

/// Log replay shifted sideways by 0, 0.1 or 0.2 m by iteration: consecutive plans differ,
/// as a learned planner's do.
struct WobblyReplay;

impl Planner for WobblyReplay {
    fn name(&self) -> &str {
        "wobbly-log-replay"
    }

    fn plan(&mut self, input: &PlannerInput, out: &mut Trajectory) -> Result<(), PlanError> {
        LogReplay.plan(input, out)?;
        let shift = 0.1 * (input.iteration % 3) as f64;
        let states: Vec<EgoState> = out
            .states()
            .iter()
            .map(|s| EgoState {
                y: s.y + shift,
                ..*s
            })
            .collect();
        out.assign(&states).map_err(|source| PlanError::Trajectory {
            planner: self.name().to_owned(),
            source,
        })
    }
}

#[test]
fn the_adapter_in_simulate_drives_as_the_policy_in_the_env() {
    the_adapter_drives_as_in_the_env(training_config(), false);
}

#[test]
fn an_adapter_that_sees_the_previous_plan_drives_as_in_the_env() {
    let mut config = training_config();
    config.observation.previous_plan = true;
    the_adapter_drives_as_in_the_env(config, true);
}

#[test]
fn a_residual_adapter_that_sees_lqr_drives_as_in_the_env() {
    let mut config = training_config();
    config.action.residual_lqr = true;
    config.action.accel_scale = 1.0;
    config.action.steering_rate_scale = 0.2;
    config.observation.lqr_command = true;
    config.observation.previous_plan = true;
    the_adapter_drives_as_in_the_env(config, true);
}

#[test]
fn a_residual_adapter_on_ilqr_drives_as_in_the_env() {
    let mut config = training_config();
    config.action.residual_lqr = true;
    config.action.base_tracker = BaseTracker::Ilqr;
    config.action.accel_scale = 1.0;
    config.action.steering_rate_scale = 0.2;
    config.observation.lqr_command = true;
    config.observation.previous_plan = true;
    the_adapter_drives_as_in_the_env(config, true);
}

/// Trains on one scenario under `config`, then drives it with the policy in the env and
/// with the checkpoint in `simulate` (behind log replay, or the wobbly one): the same egos.
fn the_adapter_drives_as_in_the_env(config: EnvConfig, wobbly: bool) {
    let scenarios: Arc<[Scenario]> =
        vec![generate(ScenarioType::StartingLeftTurn, 5).unwrap()].into();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("adapter.safetensors");
    let trainer = trained(
        &scenarios,
        &config,
        &path,
        serde_json::json!({ ENV_CONFIG_KEY: config }),
    );

    // the policy drives the env (no early termination), deterministic mean actions
    let eval = EnvConfig {
        autoreset: AutoresetMode::NextStep,
        order: EpisodeOrder::Sequential,
        random_start: false,
        perturbation: None,
        termination: TerminationConfig {
            max_deviation_m: None,
            collision: false,
            ..TerminationConfig::default()
        },
        ..config.clone()
    };
    let planner = if wobbly {
        EnvPlanner::PerEpisode(Arc::new(|_: &Scenario| {
            Box::new(WobblyReplay) as Box<dyn Planner>
        }))
    } else {
        EnvPlanner::log_replay()
    };
    let mut env = VecEnv::new(scenarios.clone(), planner, 1, eval).unwrap();
    let mut obs = env.reset(0).unwrap().obs.to_vec();
    if wobbly {
        // the previous plan's block differs from the current one's from the second step on
        let block = 5 * config.observation.plan_times_s.len();
        let v = env.step(&[0.0, 0.0]).unwrap().obs.to_vec();
        assert!(
            (v[1] - v[block + 1]).abs() > 0.05,
            "{} {}",
            v[1],
            v[block + 1]
        );
        obs = env.reset(0).unwrap().obs.to_vec();
        assert_eq!(
            obs[..block],
            obs[block..2 * block],
            "first step: the current plan twice"
        );
    }
    let mut env_egos: Vec<EgoState> = vec![*env.episode(0).ego()];
    let mut action = [0.0f32; 2];
    loop {
        trainer.mean_action(&obs, 1, &mut action).unwrap();
        let v = env.step(&action).unwrap();
        let done = v.terminated[0] || v.truncated[0];
        obs = v.obs.to_vec();
        env_egos.push(*env.episode(0).ego());
        if done {
            break;
        }
    }

    // the checkpoint drives simulate as a tracker
    let checkpoint = AdapterCheckpoint::load(&path).unwrap();
    let mut controller =
        TwoStageController::new(checkpoint.tracker().unwrap(), KinematicBicycle::default());
    let mut planner: Box<dyn Planner> = if wobbly {
        Box::new(WobblyReplay)
    } else {
        Box::new(LogReplay)
    };
    let h = simulate(
        &scenarios[0],
        planner.as_mut(),
        &mut controller,
        SimMode::ClosedLoopNonReactive,
    )
    .unwrap();
    assert_eq!(h.ego.len(), env_egos.len());
    for (k, (a, b)) in h.ego.iter().zip(&env_egos).enumerate() {
        assert_eq!(a, b, "iteration {k}");
    }
    // the policy is not a no-op: it moved the ego off the log somewhere
    let s = &scenarios[0];
    let off = h.ego.iter().enumerate().map(|(k, e)| {
        let l = s.ego[s.history_frames + k];
        (e.x - l.x).hypot(e.y - l.y)
    });
    assert!(off.fold(0.0, f64::max) > 0.01);
}

/// A real Waymo log (`../shared/womd_dev/test.json`) runs to its last iteration behind the
/// adapter, plain and residual, though its log-replay plans shorten towards the end.
#[test]
fn the_adapter_runs_a_womd_log_to_its_last_iteration() {
    let fixture = std::env::var_os("GAPSIM_SHARED")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("womd_dev/test.json");
    assert!(fixture.is_file(), "{} not found", fixture.display());
    let womd = gapsim_env::scenario::womd::import_womd(&fixture).unwrap();
    let scenarios: Arc<[Scenario]> =
        vec![generate(ScenarioType::FollowingLaneWithLead, 5).unwrap()].into();
    let dir = tempfile::tempdir().unwrap();
    for residual in [false, true] {
        let mut config = training_config();
        config.action.residual_lqr = residual;
        config.observation.lqr_command = residual;
        let path = dir.path().join(format!("adapter-{residual}.safetensors"));
        trained(
            &scenarios,
            &config,
            &path,
            serde_json::json!({ ENV_CONFIG_KEY: config }),
        );
        let checkpoint = AdapterCheckpoint::load(&path).unwrap();
        let mut controller =
            TwoStageController::new(checkpoint.tracker().unwrap(), KinematicBicycle::default());
        let h = simulate(
            &womd,
            &mut LogReplay,
            &mut controller,
            SimMode::ClosedLoopNonReactive,
        )
        .unwrap_or_else(|e| panic!("residual {residual}: {e}"));
        assert_eq!(h.ego.len(), womd.iterations + 1, "residual {residual}");
    }
}

#[test]
fn checkpoints_that_cannot_drive_are_refused() {
    let scenarios: Arc<[Scenario]> =
        vec![generate(ScenarioType::FollowingLaneWithLead, 5).unwrap()].into();
    let config = training_config();
    let dir = tempfile::tempdir().unwrap();

    let no_meta = dir.path().join("no-meta.safetensors");
    trained(&scenarios, &config, &no_meta, serde_json::json!({}));
    let e = AdapterCheckpoint::load(&no_meta).unwrap_err().to_string();
    assert!(
        e.contains("no-meta.safetensors") && e.contains("env_config"),
        "{e}"
    );

    // the stored layout is not what this env config gives (as after a layout change)
    let other = dir.path().join("other-layout.safetensors");
    let changed = EnvConfig {
        observation: ObservationConfig {
            plan_times_s: vec![0.5, 1.0],
            ..ObservationConfig::default()
        },
        ..config.clone()
    };
    trained(
        &scenarios,
        &config,
        &other,
        serde_json::json!({ ENV_CONFIG_KEY: changed }),
    );
    let e = AdapterCheckpoint::load(&other).unwrap_err();
    assert!(matches!(e, AdapterError::LayoutMismatch { .. }), "{e}");
    let e = e.to_string();
    assert!(e.contains("gapsim-obs/1") && e.contains("0.5"), "{e}");

    // agents in the observation: fine in the env, impossible for a tracker
    let agents = dir.path().join("agents.safetensors");
    let with_agents = EnvConfig {
        observation: ObservationConfig {
            agents: 2,
            ..ObservationConfig::default()
        },
        ..config.clone()
    };
    trained(
        &scenarios,
        &with_agents,
        &agents,
        serde_json::json!({ ENV_CONFIG_KEY: with_agents }),
    );
    let e = AdapterCheckpoint::load(&agents).unwrap_err().to_string();
    assert!(
        e.contains("a tracker sees only the ego and the plan"),
        "{e}"
    );

    let missing = AdapterCheckpoint::load(dir.path().join("nope.safetensors")).unwrap_err();
    assert!(
        missing.to_string().contains("nope.safetensors"),
        "{missing}"
    );
}
