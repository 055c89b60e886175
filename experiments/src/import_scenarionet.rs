//! `gapsim import-scenarionet`: ScenarioNet datasets (nuScenes, nuPlan, Waymo, Argoverse 2,
//! Lyft as ScenarioNet converts them) to gapsim scenarios, in parallel.

use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::scenario::scenarionet::{import_file, scenario_files, ImportSummary};
use gapsim_env::scenario::{save_scenario_json, save_suite, Suite};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `gapsim import-scenarionet`.
#[derive(Args)]
pub struct ImportScenarioNetArgs {
    /// ScenarioNet dataset folders (with dataset_summary.pkl / dataset_mapping.pkl, or
    /// holding sd_*.pkl / digit-named .pkl files) or single scenario files.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Folder for the imported scenarios (NAME.json each, or the suite file).
    #[arg(long, default_value = "scenarios")]
    out: PathBuf,
    /// Write one binary suite OUT/NAME.bin instead of a JSON file per scenario.
    #[arg(long)]
    suite: Option<String>,
}

/// Peak resident memory of this process [bytes] (Linux `VmHWM`), if readable.
fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// `gapsim import-scenarionet`.
pub fn import_scenarionet(args: ImportScenarioNetArgs) -> Result<ExitCode> {
    let mut files = Vec::new();
    for input in &args.inputs {
        files.extend(scenario_files(input)?);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = ProgressBar::new(files.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} scenarios ({per_sec}, eta {eta})",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    bar.set_message("importing");
    let t = Instant::now();
    let write_json = args.suite.is_none();
    let results: Vec<_> = files
        .par_iter()
        .map(|f| {
            let r = import_file(f).map_err(anyhow::Error::from).and_then(|i| {
                if write_json {
                    let out = args.out.join(format!("{}.json", i.scenario.name));
                    save_scenario_json(&out, &i.scenario)?;
                }
                Ok(i)
            });
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    let mut summary = ImportSummary::default();
    let mut scenarios = Vec::new();
    let mut failed = 0;
    for r in results {
        match r {
            Ok(i) => {
                summary.add(&i);
                if !write_json {
                    scenarios.push(i.scenario);
                }
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                failed += 1;
            }
        }
    }
    if let Some(name) = &args.suite {
        let path = args.out.join(format!("{name}.bin"));
        let suite = Suite {
            name: name.clone(),
            seed: 0,
            generator_version: gapsim_env::scenario::scenarionet::IMPORTER_VERSION.into(),
            scenarios,
        };
        save_suite(&path, &suite)?;
        println!(
            "{}: suite of {} scenarios",
            path.display(),
            suite.scenarios.len()
        );
    } else {
        println!(
            "{}: {} scenario files",
            args.out.display(),
            summary.scenarios
        );
    }
    println!(
        "{} scenarios imported in {:.2} s ({:.1} scenarios/s, {} threads), peak memory {}",
        summary.scenarios,
        secs,
        summary.scenarios as f64 / secs.max(1e-9),
        rayon::current_num_threads(),
        peak_resident_bytes()
            .map(|b| format!("{:.0} MB", b as f64 / 1e6))
            .unwrap_or_else(|| "unknown".into())
    );
    println!(
        "{} agents, {} lanes, {} traffic lights",
        summary.agents, summary.lanes, summary.traffic_lights
    );
    if !summary.dropped.is_empty() {
        println!("left out or changed:");
        for (what, n) in &summary.dropped {
            println!("  {n:>8}  {what}");
        }
    }
    if failed > 0 {
        bail!("{failed} of {} files could not be imported", files.len());
    }
    Ok(ExitCode::SUCCESS)
}
