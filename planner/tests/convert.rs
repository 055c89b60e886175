//! A released PlanTF Lightning checkpoint (keys prefixed `model.`, beside Lightning's own
//! entries) converted by `scripts/convert_plantf_checkpoint.py` loads by the original names
//! and reproduces the original network's outputs. The checkpoint is made here from the
//! conformance fixture's perturbed weights (`../shared/plantf_conformance`).

use std::collections::HashMap;
use std::process::Command;

use gapsim_planner::batch::Batch;
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::plantf::PlanTfNetwork;
use tch::Tensor;

mod common;

use common::{plantf_fixtures, python, repo};

#[test]
fn converted_lightning_checkpoint_reproduces_the_original_outputs() {
    let fixtures = plantf_fixtures();
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("planTF.ckpt");
    let make_ckpt = format!(
        "import torch\nfrom safetensors.torch import load_file\n\
         w = load_file({:?})\n\
         torch.save({{'epoch': 24, 'global_step': 1000, 'state_dict': {{'model.' + k: v for k, v in w.items()}}}}, {:?})\n",
        fixtures.join("plantf_seed1_perturbed_weights.safetensors"),
        ckpt
    );
    let out = Command::new(python())
        .arg("-c")
        .arg(make_ckpt)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let converted = dir.path().join("plantf.safetensors");
    let out = Command::new(python())
        .arg(repo().join("scripts/convert_plantf_checkpoint.py"))
        .arg(&ckpt)
        .arg(&converted)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let file = WeightsFile::read(&converted).unwrap();
    assert!(!file.is_gapsim_checkpoint());
    let net = PlanTfNetwork::from_file(&file).unwrap();
    let inputs: HashMap<String, Tensor> =
        Tensor::read_safetensors(fixtures.join("plantf_seed1_inputs.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let batch = Batch::from_named(inputs).unwrap();
    let golden: HashMap<String, Tensor> =
        Tensor::read_safetensors(fixtures.join("plantf_seed1_perturbed_outputs.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let out = tch::no_grad(|| net.model().forward_t(&batch, false));
    for (name, ours) in [
        ("trajectory", &out.trajectory),
        ("probability", &out.probability),
        ("prediction", &out.prediction),
        ("output_trajectory", &out.output_trajectory),
    ] {
        let diff = (ours - &golden[name]).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "{name}: max abs difference {diff}");
    }
}

#[test]
fn a_checkpoint_without_model_keys_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("other.ckpt");
    let script = format!(
        "import torch\ntorch.save({{'state_dict': {{'net.w': torch.zeros(2)}}}}, {ckpt:?})\n"
    );
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(python())
        .arg(repo().join("scripts/convert_plantf_checkpoint.py"))
        .arg(&ckpt)
        .arg(dir.path().join("x.safetensors"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no `model.` keys"), "{err}");
}
