//! The determinism and resume contract of the trainer.

mod common;

use gapsim_adapter::config::MAX_BATCH_STEPS;
use gapsim_adapter::toy::TargetReaching;
use gapsim_adapter::{
    AdapterError, Checkpoint, LogStd, PpoConfig, Trainer, UpdateStats, UpdateTiming,
};
use gapsim_env::rl::AutoresetMode;

const LAYOUT: &str = "toy: position - target";

fn config(log_std: LogStd) -> PpoConfig {
    PpoConfig {
        log_std,
        ..common::toy_config(1_000_000)
    }
}

/// Runs `updates` updates, returning their stats without the timings.
fn run(trainer: &mut Trainer, updates: usize) -> Vec<UpdateStats> {
    let mut env = common::toy_env();
    (0..updates)
        .map(|_| UpdateStats {
            timing: UpdateTiming::default(),
            ..trainer.update(&mut env).unwrap()
        })
        .collect()
}

/// Saves `trainer` and reads the file back: every tensor and the header.
fn snapshot(trainer: &Trainer, dir: &std::path::Path, name: &str) -> Checkpoint {
    let path = dir.join(name);
    trainer
        .save(&path, LAYOUT, &serde_json::json!({"run": "resume test"}))
        .unwrap();
    Checkpoint::read(&path, LAYOUT).unwrap()
}

/// K + M updates in one go equal K updates, save, load into a fresh trainer, M updates:
/// identical UpdateStats (all fields but timings) and identical tensors (weights and
/// Adam moments, compared exactly) and header (normaliser, counters, Adam step), for both
/// log-std modes.
#[test]
fn resume_equals_uninterrupted() {
    let (k, m) = (3, 2);
    let dir = tempfile::tempdir().unwrap();
    for log_std in [
        LogStd::StateIndependent { init: 0.0 },
        LogStd::StateDependent { init: -0.5 },
    ] {
        let mut straight = Trainer::new(config(log_std), 1, 1).unwrap();
        let straight_stats = run(&mut straight, k + m);

        let mut first = Trainer::new(config(log_std), 1, 1).unwrap();
        let mut resumed_stats = run(&mut first, k);
        let path = dir.path().join("k.safetensors");
        first.save(&path, LAYOUT, &serde_json::Value::Null).unwrap();
        drop(first);
        let mut resumed = Trainer::load(&path, LAYOUT).unwrap();
        assert_eq!(resumed.updates_done(), k as u64);
        resumed_stats.extend(run(&mut resumed, m));

        assert_eq!(straight_stats, resumed_stats);
        assert_eq!(straight_stats[4].update, 4);
        assert_eq!(straight_stats[4].global_step, 5 * 2048);
        let a = snapshot(&straight, dir.path(), "a.safetensors");
        let b = snapshot(&resumed, dir.path(), "b.safetensors");
        assert_eq!(a.header, b.header);
        assert_eq!(a.header.adam_step, (5 * 4 * 4) as u64);
        let names: Vec<&String> = a.tensors().keys().collect();
        assert_eq!(names, b.tensors().keys().collect::<Vec<_>>());
        assert!(names.iter().any(|n| n.starts_with(Checkpoint::ADAM_V)));
        for (name, tensor) in a.tensors() {
            assert!(tensor.equal(&b.tensors()[name]), "tensor {name} differs");
        }
    }
}

/// The same seed gives the same run; another seed another one.
#[test]
fn same_seed_same_run() {
    let stats = |seed| {
        run(
            &mut Trainer::new(
                PpoConfig {
                    seed,
                    ..config(LogStd::StateIndependent { init: 0.0 })
                },
                1,
                1,
            )
            .unwrap(),
            2,
        )
    };
    assert_eq!(stats(5), stats(5));
    assert_ne!(stats(5), stats(6));
}

/// A NextStep env is refused with an error naming the mode.
#[test]
fn next_step_env_is_refused() {
    let mut trainer = Trainer::new(common::toy_config(10_000), 1, 1).unwrap();
    let mut env = TargetReaching::new(32, AutoresetMode::NextStep);
    let err = trainer.update(&mut env).unwrap_err();
    assert!(
        matches!(err, AdapterError::AutoresetMode("NextStep")),
        "{err}"
    );
    assert!(err.to_string().contains("SameStep"), "{err}");
}

/// An env whose sizes differ from the trainer's, or a batch the minibatches do not
/// split, is refused.
#[test]
fn mismatched_env_is_refused() {
    let mut trainer = Trainer::new(common::toy_config(10_000), 2, 1).unwrap();
    let err = trainer
        .update(&mut common::toy_env())
        .unwrap_err()
        .to_string();
    assert_eq!(err, "env observation size: expected 2, got 1");
    let mut trainer = Trainer::new(
        PpoConfig {
            num_minibatches: 3,
            ..common::toy_config(10_000)
        },
        1,
        1,
    )
    .unwrap();
    let err = trainer
        .update(&mut common::toy_env())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("num_minibatches") && err.contains("2048"),
        "{err}"
    );
    // a batch above MAX_BATCH_STEPS is refused before its rollout buffers are allocated:
    // 32 envs x 2^22 steps (the most one env may run) would be 2^27 env steps
    let mut trainer = Trainer::new(
        PpoConfig {
            num_steps: MAX_BATCH_STEPS,
            ..common::toy_config(10_000)
        },
        1,
        1,
    )
    .unwrap();
    let err = trainer
        .update(&mut common::toy_env())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("num_steps") && err.contains("32 envs x 4194304 steps exceed the 4194304"),
        "{err}"
    );
    let err = PpoConfig {
        num_steps: MAX_BATCH_STEPS + 1,
        ..common::toy_config(10_000)
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("num_steps") && err.contains("expected 1 to 4194304"),
        "{err}"
    );
}

/// Fine-tuning starts from the checkpoint's policy and normaliser (the same deterministic
/// actions) with fresh counters, and refuses a checkpoint of another network.
#[test]
fn fine_tune_starts_from_the_checkpoint_policy() {
    let dir = tempfile::tempdir().unwrap();
    let base = config(LogStd::StateIndependent { init: 0.0 });
    let mut trained = Trainer::new(base.clone(), 1, 1).unwrap();
    run(&mut trained, 3);
    let path = dir.path().join("trained.safetensors");
    trained
        .save(&path, LAYOUT, &serde_json::Value::Null)
        .unwrap();

    let tuned = Trainer::fine_tune(
        PpoConfig {
            seed: 7,
            ..base.clone()
        },
        &path,
        LAYOUT,
    )
    .unwrap();
    assert_eq!(tuned.updates_done(), 0);
    assert_eq!(tuned.global_step(), 0);
    let obs = [-0.7f32, 0.1, 0.9, 2.0];
    let (mut a, mut b) = ([0.0f32; 4], [0.0f32; 4]);
    trained.mean_action(&obs, 4, &mut a).unwrap();
    tuned.mean_action(&obs, 4, &mut b).unwrap();
    assert_eq!(a, b);
    // a fresh trainer of the same seed acts differently: the weights came from the file
    let fresh = Trainer::new(
        PpoConfig {
            seed: 7,
            ..base.clone()
        },
        1,
        1,
    )
    .unwrap();
    fresh.mean_action(&obs, 4, &mut b).unwrap();
    assert_ne!(a, b);

    let other = PpoConfig {
        hidden: vec![8],
        ..base
    };
    let err = Trainer::fine_tune(other, &path, LAYOUT)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("hidden"), "{err}");
}
