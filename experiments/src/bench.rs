//! `gapsim bench`: timed runs of whole jobs (criterion covers the micro-benchmarks).

use anyhow::Result;
use clap::Subcommand;
use gapsim_env::scenario::generate::{generate_suite, suite_size};
use gapsim_env::scenario::{load_suite, save_suite};
use std::process::ExitCode;
use std::time::Instant;

/// What to benchmark.
#[derive(Subcommand)]
pub enum BenchCommand {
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
    let BenchCommand::Generate { seed, repeat, json } = cmd;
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
