//! Fuzzing the planner's outside inputs: PlanTF weight files (bytes, the safetensors
//! header, gapsim's header in its metadata; gapsim's checkpoints and the original network's
//! weights), network inputs (the original network's input file, edited), and the network
//! and training configs. Nothing may panic; errors name the file; weights that load build
//! a network, and inputs that load run through it. Cases per test: `GAPSIM_FUZZ_CASES`
//! (`make fuzz`), else 32.

mod common;
#[path = "../../env/tests/fuzzing/mod.rs"]
mod fuzzing;

use fuzzing::{
    cases, json_mutation, mutate_bytes, mutate_json, mutate_safetensors, scratch, ByteEdit,
};
use gapsim_planner::checkpoint::{PlanTfHeader, WeightsFile};
use gapsim_planner::conformance::read_batch;
use gapsim_planner::plantf::PlanTfNetwork;
use gapsim_planner::train::TrainConfig;
use gapsim_planner::{FeatureConfig, PlanTf, PlanTfConfig};
use proptest::prelude::*;
use std::path::Path;
use std::sync::{Mutex, OnceLock};
use tch::{nn, Device};

fn tiny() -> PlanTfConfig {
    PlanTfConfig {
        dim: 16,
        encoder_depth: 1,
        num_heads: 2,
        num_modes: 2,
        ..PlanTfConfig::paper()
    }
}

/// A tiny gapsim PlanTF checkpoint.
fn seed_checkpoint() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = PlanTf::new(vs.root(), &tiny()).unwrap();
        let path = scratch().join("seed.safetensors");
        WeightsFile::write(
            &path,
            &PlanTfHeader::new(tiny(), FeatureConfig::default()),
            &vs,
            &[],
        )
        .unwrap();
        std::fs::read(path).unwrap()
    })
}

fn read(p: &Path) -> &'static [u8] {
    static ORIGINAL: OnceLock<Vec<u8>> = OnceLock::new();
    ORIGINAL.get_or_init(|| std::fs::read(p).unwrap())
}

/// A tiny network (fresh weights) that runs the fuzzed inputs.
fn network() -> &'static Mutex<(nn::VarStore, PlanTf)> {
    static NET: OnceLock<Mutex<(nn::VarStore, PlanTf)>> = OnceLock::new();
    NET.get_or_init(|| {
        tch::manual_seed(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PlanTf::new(vs.root(), &tiny()).unwrap();
        Mutex::new((vs, net))
    })
}

/// Loads `bytes` as a weights file and builds its network; an error must name the file.
fn check_weights(name: &str, bytes: &[u8]) -> Result<(), TestCaseError> {
    let path = scratch().join(name);
    match WeightsFile::from_bytes(bytes.to_vec(), path).and_then(|f| PlanTfNetwork::from_file(&f)) {
        Ok(_) => {}
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.contains(name), "the error does not name the file: {m}");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn gapsim_checkpoints(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = seed_checkpoint();
        check_weights("bytes.safetensors", &mutate_bytes(seed, &edits))?;
        check_weights("header.safetensors", &mutate_safetensors(seed, &json, false))?;
        check_weights("meta.safetensors", &mutate_safetensors(seed, &json, true))?;
    }

    #[test]
    fn original_weights(json in json_mutation()) {
        let seed = read(&common::plantf_fixtures().join("plantf_seed1_weights.safetensors"));
        check_weights("original.safetensors", &mutate_safetensors(seed, &json, false))?;
    }

    #[test]
    fn network_inputs(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        static SEED: OnceLock<Vec<u8>> = OnceLock::new();
        let seed = SEED.get_or_init(|| {
            std::fs::read(common::plantf_fixtures().join("plantf_seed1_inputs.safetensors")).unwrap()
        });
        for (name, bytes) in [
            ("inputs-bytes.safetensors", mutate_bytes(seed, &edits)),
            ("inputs-header.safetensors", mutate_safetensors(seed, &json, false)),
        ] {
            let path = scratch().join(name);
            std::fs::write(&path, &bytes).unwrap();
            match read_batch(&path) {
                Ok(batch) => {
                    let guard = network().lock().unwrap_or_else(|e| e.into_inner());
                    let _ = tch::no_grad(|| guard.1.f_forward_t(&batch, false));
                }
                Err(e) => {
                    let m = e.to_string();
                    prop_assert!(m.contains(name), "the error does not name the file: {m}");
                }
            }
        }
    }

    #[test]
    fn configs(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let model = serde_json::to_vec(&PlanTfConfig::paper()).unwrap();
        for bytes in [mutate_bytes(&model, &edits), mutate_json(&model, &json)] {
            if let Ok(c) = serde_json::from_slice::<PlanTfConfig>(&bytes) {
                let _ = c.validate();
            }
        }
        let train = serde_json::to_vec(&TrainConfig::small()).unwrap();
        for bytes in [mutate_bytes(&train, &edits), mutate_json(&train, &json)] {
            if let Ok(c) = serde_json::from_slice::<TrainConfig>(&bytes) {
                let _ = c.validate();
            }
        }
    }
}
