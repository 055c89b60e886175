//! nuPlan conformance: every case of `../shared/conformance` (nuPlan devkit goldens) must be
//! reproduced within 1e-4 m and 1e-5 rad at every step, by all three controllers.

use gapsim_env::conformance::run_directory;
use std::path::PathBuf;

fn shared_conformance() -> PathBuf {
    let dir = std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("conformance");
    assert!(
        dir.is_dir(),
        "{} not found: the nuPlan conformance cases live in shared/ beside the checkout (or set GAPSIM_SHARED)",
        dir.display()
    );
    dir
}

#[test]
fn nuplan_conformance_cases_pass_for_every_controller() {
    let reports = run_directory(&shared_conformance()).expect("conformance folder readable");
    assert!(
        reports.len() >= 15,
        "expected at least 5 cases x 3 controllers, got {}",
        reports.len()
    );
    let failures: Vec<String> = reports
        .iter()
        .filter(|r| !r.passes())
        .map(|r| format!("{} {}: {:?}", r.case, r.controller.name(), r.outcome))
        .collect();
    assert!(failures.is_empty(), "mismatches:\n{}", failures.join("\n"));
    for controller in ["lqr", "ilqr", "perfect"] {
        assert!(reports.iter().any(|r| r.controller.name() == controller));
    }
}
