//! `gapsim conformance`: every tracker conformance case of a folder against nuPlan's
//! expected results.

use anyhow::{bail, Result};
use clap::Args;
use gapsim_env::conformance::{run_directory, HEADING_TOLERANCE, POSITION_TOLERANCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim conformance`.
#[derive(Args)]
pub struct ConformanceArgs {
    /// Folder holding NAME.json cases and NAME.CONTROLLER.expected.json results.
    dir: PathBuf,
}

/// `gapsim conformance`.
pub fn conformance(args: ConformanceArgs) -> Result<ExitCode> {
    let reports = run_directory(&args.dir)?;
    if reports.is_empty() {
        bail!("{}: no case files (NAME.json) found", args.dir.display());
    }
    println!(
        "{:<32} {:<8} {:>14} {:>14} {:>6}  result",
        "case", "ctrl", "max pos [m]", "max head [rad]", "step"
    );
    let mut failed = 0;
    for r in &reports {
        match &r.outcome {
            Ok(d) => {
                let verdict = if d.passes() { "ok" } else { "MISMATCH" };
                println!(
                    "{:<32} {:<8} {:>14.3e} {:>14.3e} {:>6}  {verdict}",
                    r.case,
                    r.controller.name(),
                    d.max_position,
                    d.max_heading,
                    d.worst_step
                );
            }
            Err(e) => println!(
                "{:<32} {:<8} {:>14} {:>14} {:>6}  ERROR: {e}",
                r.case,
                r.controller.name(),
                "-",
                "-",
                "-"
            ),
        }
        if !r.passes() {
            failed += 1;
        }
    }
    Ok(folder_verdict(
        failed,
        reports.len(),
        &format!(
            "case/controller pairs within {POSITION_TOLERANCE:e} m and {HEADING_TOLERANCE:e} rad"
        ),
    ))
}

/// Ends a folder check (`gapsim conformance DIR`, `gapsim score DIR`): prints "K of N
/// `passing`" and exits non-zero when any of the `total` failed.
pub fn folder_verdict(failed: usize, total: usize, passing: &str) -> ExitCode {
    println!("{} of {total} {passing}", total - failed);
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
