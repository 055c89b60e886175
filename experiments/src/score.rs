//! `gapsim score`: scores metric conformance cases (`gapsim-metric-case/1`) as nuPlan's
//! metric engine does and writes `gapsim-metric-result/1` results; on a folder, compares
//! every case with nuPlan's result beside it (`spec/metric-conformance.md`).

use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::metrics::case::{
    check_directory, compare, CaseOutcome, CaseReport, ExpectedResult, MetricCase, EXPECTED_SUFFIX,
    SCORE_TOLERANCE, TTC_TOLERANCE,
};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim score`.
#[derive(Args)]
pub struct ScoreArgs {
    /// A case file (CASE.json), or a folder of cases with their CASE.nuplan.expected.json.
    path: PathBuf,
    /// Where to write the result of a case file (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `gapsim score`.
pub fn score(args: ScoreArgs) -> Result<ExitCode> {
    if args.path.is_dir() {
        if args.out.is_some() {
            bail!("--out takes a case file, not a folder");
        }
        return score_directory(&args);
    }
    let case = MetricCase::load(&args.path)?;
    let result = case.score();
    if let Some(e) = &result.error {
        eprintln!(
            "{}: nuPlan's metric engine fails here: {}",
            case.name, e.exception
        );
    }
    let json = result.to_json();
    match &args.out {
        Some(path) => gapsim_env::atomic_file::write(path, json.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => println!("{json}"),
    }
    // nuPlan's result beside the case, if any: say whether it agrees.
    let file = args
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned());
    let stem = file.as_deref().and_then(|n| n.strip_suffix(".json"));
    let expected_path = stem.map(|s| args.path.with_file_name(format!("{s}{EXPECTED_SUFFIX}")));
    let Some(expected_path) = expected_path.filter(|p| p.is_file()) else {
        return Ok(ExitCode::SUCCESS);
    };
    let expected = ExpectedResult::load(&expected_path)?;
    if expected.error.is_some() {
        eprintln!(
            "{}: nuPlan's metric engine fails on this case; not compared",
            case.name
        );
        return Ok(ExitCode::SUCCESS);
    }
    let differences = compare(&result, &expected);
    if differences.is_empty() {
        eprintln!(
            "{}: equal to nuPlan ({})",
            case.name,
            expected_path.display()
        );
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "{}: MISMATCH with nuPlan: {}",
            case.name,
            differences.join("; ")
        );
        Ok(ExitCode::FAILURE)
    }
}

fn score_directory(args: &ScoreArgs) -> Result<ExitCode> {
    let reports = check_directory(&args.path)?;
    if reports.is_empty() {
        bail!("{}: no case files (NAME.json) found", args.path.display());
    }
    println!("{:<44} {:>10} {:>10}  result", "case", "score", "progress");
    let mut failed = 0;
    for r in &reports {
        print_row(r);
        if !r.passes() {
            failed += 1;
        }
    }
    Ok(crate::conformance::folder_verdict(
        failed,
        reports.len(),
        &format!(
            "cases equal to nuPlan (0/0.5/1 scores exactly, ratios and score within {SCORE_TOLERANCE:e}, TTC within {TTC_TOLERANCE:e})"
        ),
    ))
}

fn print_row(r: &CaseReport) {
    let fmt = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.6}"));
    let score = r.result.as_ref().and_then(|x| x.score);
    let progress = r.result.as_ref().and_then(|x| {
        x.metrics
            .get("ego_progress_along_expert_route")
            .map(|m| m.score)
    });
    let verdict = match &r.outcome {
        CaseOutcome::Match => "ok".to_string(),
        CaseOutcome::Mismatch(d) => format!("MISMATCH: {}", d.join("; ")),
        CaseOutcome::NuplanFailed(Some(e)) => {
            format!("skipped: nuPlan's engine fails; gapsim too ({e})")
        }
        CaseOutcome::NuplanFailed(None) => {
            "skipped: nuPlan's engine fails; gapsim scored it".to_string()
        }
        CaseOutcome::Unusable(e) => format!("ERROR: {e}"),
    };
    println!(
        "{:<44} {:>10} {:>10}  {verdict}",
        r.case,
        fmt(score),
        fmt(progress)
    );
}
