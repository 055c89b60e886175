//! The TorchScript planner runs a module exported by `scripts/export_torchscript_planner.py`
//! and gives the plan the exporting Python code computes on the same input; bad modules
//! and files give errors naming the file.

use std::path::{Path, PathBuf};
use std::process::Command;

use gapsim_env::planner::BatchPlanner;
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::ScenarioType;
use gapsim_env::sim::{Episode, SimMode};
use gapsim_env::trajectory::Trajectory;
use gapsim_planner::batch::FIELDS;
use gapsim_planner::features::{collate, FeatureBuilder, FeatureConfig};
use gapsim_planner::neural::NeuralPlanner;
use gapsim_planner::torchscript::TorchScriptNetwork;
use tch::Tensor;

mod common;

use common::{python, repo};

fn export(dir: &Path, io: Option<(&Path, &Path)>) -> PathBuf {
    let module = dir.join("planner.pt");
    let mut cmd = Command::new(python());
    cmd.arg(repo().join("scripts/export_torchscript_planner.py"))
        .arg(&module);
    if let Some((input, output)) = io {
        cmd.arg("--input").arg(input).arg("--output").arg(output);
    }
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {} (run `make venv`): {e}", python().display()));
    assert!(
        out.status.success(),
        "export script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    module
}

#[test]
fn torchscript_planner_gives_the_exporting_python_codes_plan() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = generate(ScenarioType::StartingLeftTurn, 3).unwrap();
    let mut episode = Episode::new();
    episode
        .reset(&scenario, SimMode::ClosedLoopNonReactive, 30, None, false)
        .unwrap();
    let (input, _) = episode.planner_io(&scenario);
    // the batch gapsim builds for this step, given to Python as a file
    let mut builder = FeatureBuilder::new(&scenario, FeatureConfig::default()).unwrap();
    let scene = builder.build(&input);
    let batch = collate(&[&scene]);
    let named: Vec<(&str, &Tensor)> = FIELDS.iter().map(|f| f.0).zip(batch.inputs()).collect();
    let batch_file = dir.path().join("batch.safetensors");
    Tensor::write_safetensors(&named, &batch_file).unwrap();
    let plan_file = dir.path().join("plan.safetensors");
    let module = export(dir.path(), Some((&batch_file, &plan_file)));
    let python_plan = Tensor::read_safetensors(&plan_file)
        .unwrap()
        .into_iter()
        .find(|(n, _)| n == "plan")
        .expect("the script writes `plan`")
        .1;
    assert_eq!(python_plan.size(), [1, 80, 3]);

    // the network alone: the same tensor
    let net = TorchScriptNetwork::load(&module).unwrap();
    let ours = tch::no_grad(|| net.forward(&batch)).unwrap();
    let diff = (&ours - &python_plan).abs().max().double_value(&[]);
    assert!(diff < 1e-6, "max |rust - python| = {diff}");
    // the plan actually moves (the ego drives at the start of this scenario)
    let last_x = python_plan.double_value(&[0, 79, 0]);
    assert!(last_x > 1.0, "plan ends at x = {last_x}");

    // the planner: 81 states, the first the current ego, the rest the poses in the global frame
    let mut planner = NeuralPlanner::new(net, 8);
    let mut out = Trajectory::default();
    planner
        .plan_batch(std::slice::from_ref(&input), &mut [&mut out])
        .unwrap();
    let states = out.states();
    assert_eq!(states.len(), 81);
    let ego = input.ego_history.last().unwrap();
    assert_eq!(states[0], *ego);
    for (k, s) in states[1..].iter().enumerate() {
        let (px, py) = (
            python_plan.double_value(&[0, k as i64, 0]),
            python_plan.double_value(&[0, k as i64, 1]),
        );
        let (c, sn) = (ego.heading.cos(), ego.heading.sin());
        let (gx, gy) = (ego.x + c * px - sn * py, ego.y + sn * px + c * py);
        assert!(
            (s.x - gx).abs() < 1e-4 && (s.y - gy).abs() < 1e-4,
            "pose {k}: {s:?} vs ({gx}, {gy})"
        );
    }
}

#[test]
fn bad_torchscript_files_are_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.pt");
    let err = TorchScriptNetwork::load(&missing).unwrap_err().to_string();
    assert!(err.contains("nope.pt") && err.contains("no such"), "{err}");
    let junk = dir.path().join("junk.pt");
    std::fs::write(&junk, b"not a module").unwrap();
    let err = TorchScriptNetwork::load(&junk).unwrap_err().to_string();
    assert!(
        err.contains("junk.pt") && err.contains("not a TorchScript module"),
        "{err}"
    );
}
