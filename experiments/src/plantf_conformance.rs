//! `gapsim plantf-conformance`: gapsim's PlanTF network against the original network's
//! golden outputs (`../shared/plantf_conformance`).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim plantf-conformance`.
#[derive(Args)]
pub struct ConformanceArgs {
    /// The fixtures folder (weights, inputs and outputs of the original network).
    #[arg(default_value = "../shared/plantf_conformance")]
    dir: PathBuf,
}

/// `gapsim plantf-conformance`.
pub fn conformance(args: ConformanceArgs) -> Result<ExitCode> {
    let report = gapsim_planner::conformance::check(&args.dir)?;
    println!("{report}");
    Ok(if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
