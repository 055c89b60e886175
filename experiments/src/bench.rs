//! `gapsim bench`: timed runs of whole jobs (criterion covers the micro-benchmarks).

use anyhow::{Context, Result};
use clap::Subcommand;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::planner::{LogReplay, Planner};
use gapsim_env::rl::{EnvConfig, EnvPlanner, VecEnv, VectorEnv};
use gapsim_env::scenario::generate::{generate_suite, suite_size};
use gapsim_env::scenario::{load_suite, save_suite, Scenario};
use gapsim_env::sim::{run_batch, SimMode};
use gapsim_env::tracker::{Controller, ControllerKind};
use std::process::ExitCode;
use std::time::Instant;

/// What to benchmark.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// synth-test14-random end to end: log replay + LQR + IDM agents + all CLS metrics, and
    /// the same with parts switched off, to show where the time goes.
    Simulate {
        /// Suite file (default: data/suites/synth-test14-random-seed0-n20.bin, generated if missing).
        #[arg(long)]
        suite: Option<std::path::PathBuf>,
        /// Repetitions (the figures are the best of them).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// The vectorized tracking environment: env-steps per second at N = 1, 64, 1024 episodes
    /// (log replay planner, kinematic bicycle, observation and reward, autoreset included)
    /// and allocations per step after warm-up (counted when the command line is built with
    /// its `count-allocations` feature, as `make bench` builds it).
    Env {
        /// Suite file (default: data/suites/synth-test14-random-seed0-n20.bin, generated if missing).
        #[arg(long)]
        suite: Option<std::path::PathBuf>,
        /// Numbers of envs.
        #[arg(long, value_delimiter = ',', default_value = "1,64,1024")]
        num_envs: Vec<usize>,
        /// Env-steps timed per N (at least one batch step).
        #[arg(long, default_value_t = 2_000_000)]
        steps: usize,
        /// Repetitions (the figures are the best of them).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// The whole PPO loop (rollout + update) of `train-adapter`'s default preset on
    /// synth-test14-random: env-steps per second and where the time goes.
    Train {
        /// Suite file (default: data/suites/synth-test14-random-seed0-n20.bin, generated if missing).
        #[arg(long)]
        suite: Option<std::path::PathBuf>,
        /// Envs.
        #[arg(long, default_value_t = 128)]
        num_envs: usize,
        /// Timed updates (after one warm-up update).
        #[arg(long, default_value_t = 10)]
        updates: usize,
        /// libtorch threads.
        #[arg(long, default_value_t = 1)]
        torch_threads: usize,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// PlanTF planning: latency per step for one scenario (feature building + inference)
    /// and throughput batched over many scenarios, on the CPU.
    Planner {
        /// PlanTF weights (default: a fresh network of the paper's size; the timing does
        /// not depend on the weights).
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// Suite file (default: data/suites/synth-test14-random-seed0-n20.bin, generated if missing).
        #[arg(long)]
        suite: Option<std::path::PathBuf>,
        /// Scenarios planned together in the batched measurement.
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Planning steps timed (after one warm-up step).
        #[arg(long, default_value_t = 50)]
        steps: usize,
        /// libtorch threads (default: libtorch's choice, one per core).
        #[arg(long)]
        torch_threads: Option<i32>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Generate synth-test14-random (280 scenarios), save it, load it back.
    Generate {
        /// Suite seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Repetitions (the figures are the best of them).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// `gapsim bench`.
pub fn bench(cmd: BenchCommand) -> Result<ExitCode> {
    match cmd {
        BenchCommand::Generate { seed, repeat, json } => bench_generate(seed, repeat, json),
        BenchCommand::Train {
            suite,
            num_envs,
            updates,
            torch_threads,
            json,
        } => bench_train(suite, num_envs, updates, torch_threads, json),
        BenchCommand::Env {
            suite,
            num_envs,
            steps,
            repeat,
            json,
        } => bench_env(suite, &num_envs, steps, repeat, json),
        BenchCommand::Simulate {
            suite,
            repeat,
            json,
        } => bench_simulate(suite, repeat, json),
        BenchCommand::Planner {
            weights,
            suite,
            batch,
            steps,
            torch_threads,
            json,
        } => crate::bench_planner::bench_planner(
            bench_suite(suite)?,
            weights,
            batch,
            steps,
            torch_threads,
            json,
        ),
    }
}

/// The benchmark suite: `suite`, or synth-test14-random (seed 0) from its cache.
fn bench_suite(suite: Option<std::path::PathBuf>) -> Result<Vec<Scenario>> {
    let path = suite.unwrap_or_else(|| {
        crate::generate::suite_path(
            std::path::Path::new("data/suites"),
            "synth-test14-random",
            0,
            20,
        )
    });
    let scenarios = if path.is_file() {
        load_suite(&path)?.scenarios
    } else {
        let s = generate_suite("synth-test14-random", 0, 20, &|_, _| {})?;
        save_suite(&path, &s)?;
        s.scenarios
    };
    Ok(scenarios)
}

fn bench_simulate(
    suite: Option<std::path::PathBuf>,
    repeat: usize,
    json: bool,
) -> Result<ExitCode> {
    let scenarios = bench_suite(suite)?;
    let steps: usize = scenarios.iter().map(|s| s.iterations).sum();
    let time = |kind: ControllerKind, mode: SimMode, metrics: bool| -> f64 {
        let mut best = f64::INFINITY;
        for _ in 0..repeat.max(1) {
            let t = Instant::now();
            let r = run_batch(
                &scenarios,
                mode,
                &|| -> Box<dyn Planner> { Box::new(LogReplay) },
                &|| -> Box<dyn Controller> {
                    kind.build(VehicleModel::default(), ActuatorConfig::default())
                        .expect("default controllers are valid")
                },
                &|s, h| {
                    if metrics {
                        closed_loop_score(s, h).score
                    } else {
                        0.0
                    }
                },
                &|_, _| {},
            );
            std::hint::black_box(r);
            best = best.min(t.elapsed().as_secs_f64());
        }
        best
    };
    let full = time(ControllerKind::Lqr, SimMode::ClosedLoopReactive, true);
    let no_metrics = time(ControllerKind::Lqr, SimMode::ClosedLoopReactive, false);
    let no_agents = time(ControllerKind::Lqr, SimMode::ClosedLoopNonReactive, false);
    let bare = time(
        ControllerKind::Perfect,
        SimMode::ClosedLoopNonReactive,
        false,
    );
    let threads = rayon::current_num_threads();
    let parts = [
        ("metrics", full - no_metrics),
        ("IDM agents", no_metrics - no_agents),
        ("LQR + bicycle", no_agents - bare),
        ("loop, log-replay planner, history", bare),
    ];
    if json {
        println!(
            "{{\"scenarios\": {}, \"steps\": {steps}, \"threads\": {threads}, \"wall_s\": {full:.3}, \"steps_per_second\": {:.0}, \"metrics_s\": {:.3}, \"idm_agents_s\": {:.3}, \"lqr_s\": {:.3}, \"loop_s\": {bare:.3}}}",
            scenarios.len(),
            steps as f64 / full,
            parts[0].1,
            parts[1].1,
            parts[2].1
        );
    } else {
        println!(
            "{} scenarios, {steps} steps, log replay + LQR + IDM agents + all CLS metrics, {threads} threads (best of {repeat}):",
            scenarios.len()
        );
        println!(
            "  end to end {full:.2} s, {:.0} steps/s",
            steps as f64 / full
        );
        for (name, t) in parts {
            println!("  {name:<36} {t:6.2} s ({:4.1} %)", 100.0 * t / full);
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_generate(seed: u64, repeat: usize, json: bool) -> Result<ExitCode> {
    let name = "synth-test14-random";
    let per_type = suite_size(name, None)?;
    let dir = std::env::temp_dir().join(format!("gapsim-bench-{}", std::process::id()));
    let path = dir.join("suite.bin");
    let (mut gen_best, mut load_best) = (f64::INFINITY, f64::INFINITY);
    let mut count = 0;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let suite = generate_suite(name, seed, per_type, &|_, _| {})?;
        gen_best = gen_best.min(t.elapsed().as_secs_f64());
        count = suite.scenarios.len();
        save_suite(&path, &suite)?;
        drop(suite);
        let t = Instant::now();
        let loaded = load_suite(&path)?;
        load_best = load_best.min(t.elapsed().as_secs_f64());
        drop(loaded);
    }
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_dir_all(&dir);
    let threads = rayon::current_num_threads();
    if json {
        println!(
            "{{\"suite\": \"{name}\", \"scenarios\": {count}, \"threads\": {threads}, \"generate_s\": {gen_best:.3}, \"load_s\": {load_best:.3}, \"file_bytes\": {bytes}}}"
        );
    } else {
        println!("{name}: {count} scenarios on {threads} threads (best of {repeat})");
        println!(
            "  generate  {gen_best:.2} s ({:.1} ms per scenario)",
            gen_best * 1e3 / count.max(1) as f64
        );
        println!(
            "  load      {load_best:.3} s from a {:.1} MB cache file",
            bytes as f64 / 1e6
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One measured configuration of `bench env`.
struct EnvFigure {
    num_envs: usize,
    steps: usize,
    seconds: f64,
    /// `None` where the counting allocator is not installed.
    allocations_per_step: Option<f64>,
    episodes: usize,
}

/// Allocations so far, where the counting allocator is installed (the `count-allocations`
/// feature); the shipped binary runs on the system allocator and counts nothing.
fn allocations() -> Option<u64> {
    #[cfg(feature = "count-allocations")]
    return Some(gapsim_alloc_count::allocations());
    #[cfg(not(feature = "count-allocations"))]
    None
}

fn bench_env(
    suite: Option<std::path::PathBuf>,
    num_envs: &[usize],
    steps: usize,
    repeat: usize,
    json: bool,
) -> Result<ExitCode> {
    let scenarios: std::sync::Arc<[Scenario]> = bench_suite(suite)?.into();
    let threads = rayon::current_num_threads();
    // The loop runs on a worker of its own pool, as a trainer's loop can
    // (`ThreadPool::install`): a parallel call from outside a pool goes through rayon's
    // global job queue, which allocates a 63-slot block every 63 calls (0.016 per step).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("building the benchmark's thread pool")?;
    // every worker has started (a starting thread allocates) before anything is counted
    pool.broadcast(|_| ());
    let figures = pool.install(|| measure_env(&scenarios, num_envs, steps, repeat))?;
    print_env_figures(&scenarios, &figures, threads, repeat, json);
    Ok(ExitCode::SUCCESS)
}

/// Times `steps` env-steps per N (best of `repeat`) and counts the allocations.
fn measure_env(
    scenarios: &std::sync::Arc<[Scenario]>,
    num_envs: &[usize],
    steps: usize,
    repeat: usize,
) -> Result<Vec<EnvFigure>> {
    let mut figures = Vec::new();
    for &n in num_envs {
        let mut env = VecEnv::new(
            scenarios.clone(),
            EnvPlanner::log_replay(),
            n,
            EnvConfig::default(),
        )?;
        // a fixed pseudo-random policy near zero: episodes end by deviation or at the end
        // of their scenario, so resets are part of the measurement
        let mut actions = vec![0.0f32; 2 * n];
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        let mut refill = |a: &mut [f32]| {
            for v in a.iter_mut() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                *v = ((x % 2001) as f32 / 1000.0 - 1.0) * 0.2;
            }
        };
        refill(&mut actions);
        env.reset(0)?;
        let batches = steps.div_ceil(n).max(1);
        // warm-up: every buffer reaches its working size
        for _ in 0..batches.min(400) {
            env.step(&actions)?;
        }
        let mut best = f64::INFINITY;
        let (mut allocs, mut episodes) = (None, 0usize);
        for _ in 0..repeat.max(1) {
            let (a0, t) = (allocations(), Instant::now());
            let mut ended = 0;
            for _ in 0..batches {
                ended += env.step(&actions)?.finished.len();
            }
            let s = t.elapsed().as_secs_f64();
            if s < best {
                best = s;
                allocs = a0.zip(allocations()).map(|(a0, a1)| a1 - a0);
                episodes = ended;
            }
            refill(&mut actions);
        }
        figures.push(EnvFigure {
            num_envs: n,
            steps: batches * n,
            seconds: best,
            allocations_per_step: allocs.map(|a| a as f64 / batches as f64),
            episodes,
        });
    }
    Ok(figures)
}

fn print_env_figures(
    scenarios: &[Scenario],
    figures: &[EnvFigure],
    threads: usize,
    repeat: usize,
    json: bool,
) {
    if json {
        let rows: Vec<String> = figures
            .iter()
            .map(|f| {
                format!(
                    "{{\"num_envs\": {}, \"env_steps\": {}, \"seconds\": {:.4}, \"steps_per_second\": {:.0}, \"allocations_per_step\": {}, \"episodes_ended\": {}}}",
                    f.num_envs,
                    f.steps,
                    f.seconds,
                    f.steps as f64 / f.seconds,
                    f.allocations_per_step
                        .map_or_else(|| "null".to_string(), |a| a.to_string()),
                    f.episodes
                )
            })
            .collect();
        println!(
            "{{\"bench\": \"env\", \"planner\": \"log-replay\", \"vehicle_model\": \"kinematic\", \"threads\": {threads}, \"scenarios\": {}, \"results\": [{}]}}",
            scenarios.len(),
            rows.join(", ")
        );
    } else {
        println!(
            "VecEnv over {} scenarios: log replay, kinematic bicycle, observation + reward, autoreset; {threads} threads (best of {repeat})",
            scenarios.len()
        );
        println!(
            "  {:>6} {:>12} {:>14} {:>18} {:>9}",
            "N", "env-steps", "env-steps/s", "allocations/step", "episodes"
        );
        for f in figures {
            let allocations = f
                .allocations_per_step
                .map_or_else(|| "-".to_string(), |a| format!("{a:.4}"));
            println!(
                "  {:>6} {:>12} {:>14.0} {:>18} {:>9}",
                f.num_envs,
                f.steps,
                f.steps as f64 / f.seconds,
                allocations,
                f.episodes
            );
        }
        if allocations().is_none() {
            println!(
                "  (allocations are counted by a build with `--features count-allocations`, as `make bench` builds it)"
            );
        }
    }
}

fn bench_train(
    suite: Option<std::path::PathBuf>,
    num_envs: usize,
    updates: usize,
    torch_threads: usize,
    json: bool,
) -> Result<ExitCode> {
    let scenarios: std::sync::Arc<[Scenario]> = bench_suite(suite)?.into();
    let env_config = crate::train_adapter::training_env("kinematic", false);
    let mut env = VecEnv::new(
        scenarios,
        EnvPlanner::log_replay(),
        num_envs,
        env_config.clone(),
    )?;
    let ppo = gapsim_adapter::PpoConfig {
        num_threads: torch_threads,
        ..gapsim_adapter::PpoConfig::default()
    };
    let batch = num_envs * ppo.num_steps;
    let mut trainer = gapsim_adapter::Trainer::new(
        ppo.clone(),
        gapsim_env::rl::observation_size(&env_config.observation),
        2,
    )?;
    trainer.update(&mut env)?;
    let (mut env_s, mut rollout_s, mut optimise_s) = (0.0, 0.0, 0.0);
    for _ in 0..updates.max(1) {
        let t = trainer.update(&mut env)?.timing;
        env_s += t.env_s;
        rollout_s += t.rollout_s;
        optimise_s += t.optimise_s;
    }
    let steps = (batch * updates.max(1)) as f64;
    let total = rollout_s + optimise_s;
    let policy_s = rollout_s - env_s;
    if json {
        println!(
            "{{\"bench\": \"train\", \"num_envs\": {num_envs}, \"batch\": {batch}, \"updates\": {}, \"hidden\": {:?}, \"minibatches\": {}, \"epochs\": {}, \"rayon_threads\": {}, \"torch_threads\": {torch_threads}, \"steps_per_second\": {:.0}, \"env_s\": {env_s:.3}, \"policy_s\": {policy_s:.3}, \"optimise_s\": {optimise_s:.3}}}",
            updates.max(1),
            ppo.hidden,
            ppo.num_minibatches,
            ppo.update_epochs,
            rayon::current_num_threads(),
            steps / total
        );
    } else {
        println!(
            "PPO (default preset: {:?} tanh MLPs, {} minibatches x {} epochs), {num_envs} envs x {} steps = {batch} steps per update, {} updates; rayon {} threads, torch {torch_threads}:",
            ppo.hidden,
            ppo.num_minibatches,
            ppo.update_epochs,
            ppo.num_steps,
            updates.max(1),
            rayon::current_num_threads()
        );
        println!("  {:.0} env-steps/s of the whole loop", steps / total);
        for (name, t) in [
            ("env (step, observation, reward, resets)", env_s),
            ("policy in the rollout (sampling, values)", policy_s),
            ("update (GAE, minibatch epochs, Adam)", optimise_s),
        ] {
            println!(
                "  {name:<44} {:5.1} % ({:.1} us per env-step)",
                100.0 * t / total,
                1e6 * t / steps
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
