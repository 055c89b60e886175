//! `gapsim generate`: deterministic scenario suites, cached on disk.

use anyhow::{Context, Result};
use clap::Args;
use gapsim_env::scenario::generate::{generate_suite, suite_size, GENERATOR_VERSION};
use gapsim_env::scenario::{load_suite, save_suite};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `gapsim generate`.
#[derive(Args)]
pub struct GenerateArgs {
    /// synth-test14-random (20 per type), synth-val14 (100 per type) or synth-train.
    #[arg(long)]
    suite: String,
    /// Suite seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scenarios per type for synth-train (default 300, i.e. 4200 scenarios).
    #[arg(long)]
    per_type: Option<usize>,
    /// Cache folder.
    #[arg(long, default_value = "data/suites")]
    out: PathBuf,
    /// Regenerate even if the cached file is there.
    #[arg(long)]
    force: bool,
}

/// The cache file of a suite.
pub fn suite_path(dir: &Path, name: &str, seed: u64, per_type: usize) -> PathBuf {
    dir.join(format!("{name}-seed{seed}-n{per_type}.bin"))
}

/// `gapsim generate`.
pub fn generate(args: GenerateArgs) -> Result<ExitCode> {
    let per_type = suite_size(&args.suite, args.per_type)?;
    let path = suite_path(&args.out, &args.suite, args.seed, per_type);
    if path.exists() && !args.force {
        let t = Instant::now();
        match load_suite(&path) {
            Ok(s) if s.generator_version == GENERATOR_VERSION => {
                println!(
                    "{}: cached, {} scenarios (loaded in {:.2} s; --force regenerates)",
                    path.display(),
                    s.scenarios.len(),
                    t.elapsed().as_secs_f64()
                );
                return Ok(ExitCode::SUCCESS);
            }
            Ok(s) => eprintln!(
                "{}: made by {}, this is {GENERATOR_VERSION}: regenerating",
                path.display(),
                s.generator_version
            ),
            Err(e) => eprintln!("{e}: regenerating"),
        }
    }
    let total = per_type * 14;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} scenarios ({elapsed}, eta {eta})",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("generating {}", args.suite));
    let t = Instant::now();
    let suite = generate_suite(&args.suite, args.seed, per_type, &|done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    save_suite(&path, &suite)?;
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "{}: {} scenarios generated in {:.1} s ({:.1} MB)",
        path.display(),
        suite.scenarios.len(),
        t.elapsed().as_secs_f64(),
        size as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
