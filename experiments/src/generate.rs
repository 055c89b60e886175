//! `gapsim generate`: deterministic scenario suites, cached on disk.

use crate::run_output::{parse_shard, shard_range};
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::metrics::closed_loop_score;
use gapsim_env::planner::{PdmClosed, Planner};
use gapsim_env::scenario::generate::{
    generate_suite, generate_suite_part, suite_size, GENERATOR_VERSION,
};
use gapsim_env::scenario::{load_suite, save_suite, ScenarioType, Suite};
use gapsim_env::sim::{run_batch, SimMode};
use gapsim_env::tracker::{Controller, ControllerKind};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `gapsim generate`.
#[derive(Args)]
pub struct GenerateArgs {
    /// synth-test14-random (20 per type), synth-val14 (100 per type), synth-test14-hard (the
    /// 20 per type of synth-val14 that PDM-Closed scores lowest) or synth-train.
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
    /// Generate only part I of N of the suite (0 <= I < N; contiguous, in suite order) into
    /// NAME-seedS-nP.shard-I-of-N.bin; `gapsim merge-suites` joins the parts into the
    /// file one `gapsim generate` writes, byte for byte.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
}

/// The file of part `shard` of `shards` of a suite's cache file `path`.
pub fn part_path(path: &Path, shard: usize, shards: usize) -> PathBuf {
    path.with_extension(format!("shard-{shard}-of-{shards}.bin"))
}

/// The cache file of a suite.
pub fn suite_path(dir: &Path, name: &str, seed: u64, per_type: usize) -> PathBuf {
    dir.join(format!("{name}-seed{seed}-n{per_type}.bin"))
}

/// synth-test14-hard as the paper built Test14-hard: PDM-Closed (+ LQR, log-replay agents)
/// runs the 100 scenarios per type of synth-val14, and the 20 lowest-scoring per type stay.
fn generate_hard(args: &GenerateArgs) -> Result<ExitCode> {
    let path = suite_path(&args.out, "synth-test14-hard", args.seed, 20);
    if path.exists() && !args.force {
        if let Ok(s) = load_suite(&path) {
            if s.generator_version == GENERATOR_VERSION {
                println!(
                    "{}: cached, {} scenarios (--force regenerates)",
                    path.display(),
                    s.scenarios.len()
                );
                return Ok(ExitCode::SUCCESS);
            }
        }
    }
    let val_path = suite_path(&args.out, "synth-val14", args.seed, 100);
    let val = match load_suite(&val_path) {
        Ok(s) if s.generator_version == GENERATOR_VERSION => s,
        _ => {
            eprintln!(
                "generating synth-val14 (the pool) into {}",
                val_path.display()
            );
            let s = generate_suite("synth-val14", args.seed, 100, &|_, _| {})?;
            save_suite(&val_path, &s)?;
            s
        }
    };
    let bar = ProgressBar::new(val.scenarios.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "scoring the pool with PDM-Closed [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    let t = Instant::now();
    let scores = run_batch(
        &val.scenarios,
        SimMode::ClosedLoopNonReactive,
        &|| -> Box<dyn Planner> { Box::new(PdmClosed::default()) },
        &|| -> Box<dyn Controller> {
            ControllerKind::Lqr
                .build(VehicleModel::default(), ActuatorConfig::default())
                .expect("default controllers are valid")
        },
        &|s, h| closed_loop_score(s, h).score,
        &|done, _| bar.set_position(done as u64),
    );
    bar.finish_and_clear();
    let mut keep = Vec::new();
    for ty in ScenarioType::ALL {
        // failed runs score 0 (they are hard too); ties keep the pool order
        let mut of_type: Vec<(f64, usize)> = val
            .scenarios
            .iter()
            .enumerate()
            .filter(|(_, s)| s.scenario_type == Some(ty))
            .map(|(i, _)| (scores[i].as_ref().copied().unwrap_or(0.0), i))
            .collect();
        of_type.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        keep.extend(of_type.into_iter().take(20).map(|(_, i)| i));
    }
    keep.sort_unstable();
    let suite = Suite {
        name: "synth-test14-hard".into(),
        seed: args.seed,
        generator_version: GENERATOR_VERSION.into(),
        scenarios: keep.iter().map(|&i| val.scenarios[i].clone()).collect(),
    };
    save_suite(&path, &suite)?;
    println!(
        "{}: the 20 lowest-scoring of 100 per type under PDM-Closed, {} scenarios ({:.0} s)",
        path.display(),
        suite.scenarios.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// `gapsim generate`.
pub fn generate(args: GenerateArgs) -> Result<ExitCode> {
    if args.suite == "synth-test14-hard" {
        if args.shard.is_some() {
            bail!("--shard: synth-test14-hard is selected from the whole of synth-val14; generate synth-val14 in parts instead");
        }
        return generate_hard(&args);
    }
    let per_type = suite_size(&args.suite, args.per_type)?;
    let mut path = suite_path(&args.out, &args.suite, args.seed, per_type);
    let total = per_type * ScenarioType::ALL.len();
    let mut range = 0..total;
    if let Some(spec) = &args.shard {
        let (i, n) = parse_shard(spec)?;
        if n > total {
            bail!("--shard {spec}: {} has only {total} scenarios", args.suite);
        }
        range = shard_range(i, n, total);
        path = part_path(&path, i, n);
    }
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
    let bar = ProgressBar::new(range.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} scenarios ({elapsed}, eta {eta})",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("generating {}", args.suite));
    let t = Instant::now();
    let suite = generate_suite_part(&args.suite, args.seed, per_type, range, &|done, _| {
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
