//! Metric conformance: every case of `../shared/metric_conformance` (scored by nuPlan's own
//! metric code) must be reproduced: 0 / 0.5 / 1 scores exactly, progress ratios, speed
//! scores and the scenario score within 1e-9, TTC values within 1e-12.

use gapsim_env::metrics::case::{check_directory, CaseOutcome};
use std::path::PathBuf;

fn shared_cases() -> PathBuf {
    let dir = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("metric_conformance");
    assert!(
        dir.is_dir(),
        "{} not found: the metric conformance cases live in shared/ beside the checkout (or set GAPSIM_SHARED)",
        dir.display()
    );
    dir
}

#[test]
fn every_shared_case_scores_as_nuplan() {
    let reports = check_directory(&shared_cases()).expect("cases folder readable");
    assert!(
        reports.len() >= 20,
        "expected at least 20 cases, got {}",
        reports.len()
    );
    let mut failures = Vec::new();
    for r in &reports {
        let score = r.result.as_ref().and_then(|x| x.score);
        eprintln!("{:45} {:?} {:?}", r.case, score, r.outcome);
        match &r.outcome {
            CaseOutcome::Match => {}
            CaseOutcome::NuplanFailed(gapsim) => {
                eprintln!(
                    "{}: nuPlan's engine failed (skipped); gapsim: {gapsim:?}",
                    r.case
                )
            }
            CaseOutcome::Mismatch(d) => failures.push(format!("{}: {}", r.case, d.join("; "))),
            CaseOutcome::Unusable(e) => failures.push(format!("{}: {e}", r.case)),
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases differ from nuPlan:\n{}",
        failures.len(),
        reports.len(),
        failures.join("\n")
    );
}
