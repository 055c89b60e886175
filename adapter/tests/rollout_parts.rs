//! Updates from rollouts collected by workers: one worker gives exactly the single-process
//! update, several are deterministic, and parts that do not fit are refused.

mod common;

use gapsim_adapter::toy::TargetReaching;
use gapsim_adapter::{AdapterError, Checkpoint, PpoConfig, RolloutPart, Trainer, UpdateStats};
use gapsim_env::rl::AutoresetMode;

const LAYOUT: &str = "toy: position - target";

fn config(norm_reward: bool) -> PpoConfig {
    PpoConfig {
        norm_reward,
        ..common::toy_config(1_000_000)
    }
}

fn untimed(stats: UpdateStats) -> UpdateStats {
    UpdateStats {
        timing: Default::default(),
        ..stats
    }
}

/// Workers with `envs[w]` toy envs each, as a driver runs them: every update the driver's
/// state goes to a checkpoint, each worker loads it and collects its part (through bytes),
/// the driver updates from the parts.
struct Workers {
    envs: Vec<TargetReaching>,
    dir: tempfile::TempDir,
}

impl Workers {
    fn new(envs: &[usize]) -> Self {
        Self {
            envs: envs
                .iter()
                .map(|&n| TargetReaching::new(n, AutoresetMode::SameStep))
                .collect(),
            dir: tempfile::tempdir().unwrap(),
        }
    }

    fn parts(&mut self, driver: &Trainer) -> Vec<RolloutPart> {
        let path = self.dir.path().join("weights.safetensors");
        driver
            .save(&path, LAYOUT, &serde_json::Value::Null)
            .unwrap();
        self.envs
            .iter_mut()
            .enumerate()
            .map(|(w, env)| {
                let mut worker = Trainer::load(&path, LAYOUT).unwrap();
                let part = worker.collect_part(env, w as u32).unwrap();
                let bytes = part.to_bytes().unwrap();
                let back = RolloutPart::from_bytes(&bytes, "test part").unwrap();
                assert_eq!(back, part);
                back
            })
            .collect()
    }

    fn update(&mut self, driver: &mut Trainer) -> UpdateStats {
        let parts = self.parts(driver);
        untimed(driver.update_from_parts(&parts).unwrap())
    }
}

fn snapshot(trainer: &Trainer, dir: &std::path::Path, name: &str) -> Checkpoint {
    let path = dir.join(name);
    trainer
        .save(&path, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    Checkpoint::read(&path, LAYOUT).unwrap()
}

fn assert_same_state(a: &Trainer, b: &Trainer) {
    let dir = tempfile::tempdir().unwrap();
    let a = snapshot(a, dir.path(), "a.safetensors");
    let b = snapshot(b, dir.path(), "b.safetensors");
    assert_eq!(a.header, b.header);
    for (name, tensor) in a.tensors() {
        assert!(tensor.equal(&b.tensors()[name]), "tensor {name} differs");
    }
}

/// One worker with the process's 32 envs: three updates give the stats, weights, Adam
/// moments and normalisers of three `Trainer::update` calls, bit for bit (with and
/// without reward scaling, whose running statistics travel in the part too).
#[test]
fn one_worker_equals_the_single_process_trainer() {
    for norm_reward in [false, true] {
        let mut single = Trainer::new(config(norm_reward), 1, 1).unwrap();
        let mut env = common::toy_env();
        let mut driver = Trainer::new(config(norm_reward), 1, 1).unwrap();
        let mut workers = Workers::new(&[32]);
        for _ in 0..3 {
            let expected = untimed(single.update(&mut env).unwrap());
            assert_eq!(workers.update(&mut driver), expected);
        }
        assert_eq!(driver.global_step(), 3 * 32 * 64);
        assert_same_state(&single, &driver);
    }
}

/// Two workers of 16 envs: the run is a function of the seed (twice the same), it is not
/// the one-worker run (each worker draws from its own stream), and the driver's
/// normaliser has counted every observation row of both workers.
#[test]
fn two_workers_are_deterministic_and_count_every_row() {
    let run = || {
        let mut driver = Trainer::new(config(true), 1, 1).unwrap();
        let mut workers = Workers::new(&[16, 16]);
        let stats: Vec<_> = (0..2).map(|_| workers.update(&mut driver)).collect();
        (driver, stats)
    };
    let (a, stats_a) = run();
    let (b, stats_b) = run();
    assert_eq!(stats_a, stats_b);
    assert_same_state(&a, &b);
    // 2 updates x (64 steps + the reset) x 32 envs
    assert_eq!(a.normalizer().count(), (2 * 65 * 32) as f64);
    assert_eq!(stats_a[1].global_step, 2 * 32 * 64);

    let mut single = Trainer::new(config(true), 1, 1).unwrap();
    let one = untimed(single.update(&mut common::toy_env()).unwrap());
    assert_ne!(one, stats_a[0]);
}

/// Parts out of worker order, of another update, of another size, or bytes that are not
/// a part: an error that says which, and the driver unchanged.
#[test]
fn parts_that_do_not_fit_are_refused() {
    let mut driver = Trainer::new(config(false), 1, 1).unwrap();
    let mut workers = Workers::new(&[16, 16]);
    let parts = workers.parts(&driver);
    let message = |r: Result<UpdateStats, AdapterError>| match r {
        Err(AdapterError::Rollout(m)) => m,
        other => panic!("expected a rollout error, got {other:?}"),
    };

    let swapped = [parts[1].clone(), parts[0].clone()];
    assert!(message(driver.update_from_parts(&swapped)).contains("worker order"));
    assert!(message(driver.update_from_parts(&[])).contains("no rollout parts"));

    let mut other = Trainer::new(config(false), 1, 1).unwrap();
    other.update_from_parts(&parts).unwrap();
    let stale = message(other.update_from_parts(&parts));
    assert!(
        stale.contains("update 0") && stale.contains("update 1"),
        "{stale}"
    );

    let mut longer = Trainer::new(
        PpoConfig {
            num_steps: 32,
            ..config(false)
        },
        1,
        1,
    )
    .unwrap();
    assert!(message(longer.update_from_parts(&parts)).contains("64 steps"));

    let bytes = parts[0].to_bytes().unwrap();
    let err = RolloutPart::from_bytes(&bytes[..bytes.len() / 2], "part-0.bin").unwrap_err();
    assert!(err.to_string().contains("part-0.bin"), "{err}");
    assert_eq!(driver.updates_done(), 0);
    assert_eq!(driver.normalizer().count(), 0.0);
}
