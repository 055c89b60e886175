//! One full PPO update (rollout + optimisation) on the toy env with the default network
//! ([64, 64] tanh) and the default optimisation (32 minibatches, 10 epochs): 64 envs x 128
//! steps = 8,192 env steps per update. Throughput is in env steps. Set
//! `GAPSIM_BENCH_THREADS` to change libtorch's thread count (default: the config's 1).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use gapsim_adapter::toy::TargetReaching;
use gapsim_adapter::{PpoConfig, Trainer};
use gapsim_env::rl::AutoresetMode;

const ENVS: usize = 64;
const STEPS: usize = 128;

fn config() -> PpoConfig {
    let threads = std::env::var("GAPSIM_BENCH_THREADS")
        .ok()
        .and_then(|t| t.parse().ok());
    PpoConfig {
        num_steps: STEPS,
        num_threads: threads.unwrap_or(PpoConfig::default().num_threads),
        ..PpoConfig::default()
    }
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("ppo");
    group.throughput(Throughput::Elements((ENVS * STEPS) as u64));
    group.sample_size(10);
    let mut env = TargetReaching::new(ENVS, AutoresetMode::SameStep);
    let mut trainer = Trainer::new(config(), 1, 1).expect("valid config");
    let mut last = None;
    group.bench_function("update_64x128", |b| {
        b.iter(|| last = Some(trainer.update(&mut env).expect("toy env update")))
    });
    if let Some(stats) = last {
        let t = stats.timing;
        println!(
            "last update: rollout {:.1} ms ({:.0} steps/s), optimisation {:.1} ms, whole update {:.0} steps/s",
            t.rollout_s * 1e3,
            t.rollout_steps_per_s,
            t.optimise_s * 1e3,
            t.steps_per_s
        );
    }
    group.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
