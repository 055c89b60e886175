//! `gapsim import-womd`: GPUDrive / Waymo Open Motion JSON files to gapsim scenarios.

use anyhow::{bail, Result};
use clap::Args;
use gapsim_env::scenario::save_scenario_json;
use gapsim_env::scenario::womd::import_womd;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim import-womd`.
#[derive(Args)]
pub struct ImportArgs {
    /// GPUDrive / Waymo Open Motion JSON files.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Folder for the imported scenarios (NAME.json each).
    #[arg(long, default_value = "scenarios")]
    out: PathBuf,
}

/// `gapsim import-womd`.
pub fn import(args: ImportArgs) -> Result<ExitCode> {
    let mut failed = 0;
    for f in &args.files {
        match import_womd(f) {
            Ok(s) => {
                let out = args.out.join(format!("{}.json", s.name));
                save_scenario_json(&out, &s)?;
                println!(
                    "{} -> {} ({} frames, {} agents, {} lanes)",
                    f.display(),
                    out.display(),
                    s.frames(),
                    s.agents.len(),
                    s.map.lanes.len()
                );
            }
            Err(e) => {
                eprintln!("error: {e}");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        bail!(
            "{failed} of {} files could not be imported",
            args.files.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
