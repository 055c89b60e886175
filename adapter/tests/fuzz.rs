//! Fuzzing the adapter's outside inputs: checkpoint files (bytes, the safetensors header,
//! gapsim's header in its metadata) and PPO configs. A parser must never panic (a corrupt
//! header asking for a network of 50000 x 50000 must be refused before it is built); an
//! error names the file. A checkpoint that loads must act without a panic. Cases per test:
//! `GAPSIM_FUZZ_CASES` (`make fuzz`), else 32.

#[path = "../../env/tests/fuzzing/mod.rs"]
mod fuzzing;

use fuzzing::{
    cases, json_mutation, mutate_bytes, mutate_json, mutate_safetensors, scratch, ByteEdit,
};
use gapsim_adapter::tracker::ENV_CONFIG_KEY;
use gapsim_adapter::{AdapterCheckpoint, Checkpoint, InferencePolicy, PpoConfig, Trainer};
use gapsim_env::rl::{observation_layout, observation_size, EnvConfig};
use proptest::prelude::*;

use std::sync::OnceLock;

/// A small adapter checkpoint, as `train-adapter` writes one (with its env config).
fn seed_checkpoint() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let env = EnvConfig::default();
        let ppo = PpoConfig {
            hidden: vec![8, 8],
            ..PpoConfig::default()
        };
        let trainer = Trainer::new(ppo, observation_size(&env.observation), 2).unwrap();
        let path = scratch().join("seed.safetensors");
        trainer
            .save(
                &path,
                &observation_layout(&env.observation),
                &serde_json::json!({ ENV_CONFIG_KEY: env }),
            )
            .unwrap();
        std::fs::read(path).unwrap()
    })
}

/// Loads `bytes` as a checkpoint and as a tracker; an error must name the file, a policy
/// that loads must act.
fn check(name: &str, bytes: &[u8]) -> Result<(), TestCaseError> {
    let path = scratch().join(name);
    std::fs::write(&path, bytes).unwrap();
    match Checkpoint::from_bytes(bytes, &path, None) {
        Ok(c) => {
            if let Ok(policy) = InferencePolicy::from_checkpoint(c) {
                let obs = vec![0.0f32; policy.obs_size()];
                let mut action = vec![0.0f32; policy.action_size()];
                let _ = policy.act(&obs, 1, &mut action);
            }
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.contains(name), "the error does not name the file: {m}");
        }
    }
    if let Err(e) = AdapterCheckpoint::load(&path).and_then(|c| c.tracker().map(|_| ())) {
        let m = e.to_string();
        prop_assert!(m.contains(name), "the error does not name the file: {m}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn checkpoints(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = seed_checkpoint();
        check("bytes.safetensors", &mutate_bytes(seed, &edits))?;
        check("header.safetensors", &mutate_safetensors(seed, &json, false))?;
        check("meta.safetensors", &mutate_safetensors(seed, &json, true))?;
    }

    #[test]
    fn ppo_configs(edits in prop::collection::vec(any::<ByteEdit>(), 1..6), json in json_mutation()) {
        let seed = serde_json::to_vec(&PpoConfig::default()).unwrap();
        for bytes in [mutate_bytes(&seed, &edits), mutate_json(&seed, &json)] {
            if let Ok(config) = serde_json::from_slice::<PpoConfig>(&bytes) {
                let _ = config.validate();
            }
        }
    }
}

#[test]
fn a_header_asking_for_a_huge_network_is_refused_at_once() {
    let seed = seed_checkpoint();
    let huge = mutate_safetensors_hidden(seed, &[50_000, 50_000]);
    let path = scratch().join("huge.safetensors");
    let start = std::time::Instant::now();
    let e = Checkpoint::from_bytes(&huge, &path, None)
        .and_then(InferencePolicy::from_checkpoint)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("huge.safetensors"), "{e}");
    // refused from the header, not after building 2.5e9 weights
    assert!(start.elapsed().as_secs() < 5);
}

/// The seed checkpoint with `config.hidden` in gapsim's header replaced.
fn mutate_safetensors_hidden(bytes: &[u8], hidden: &[usize]) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut outer: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let meta = outer["__metadata__"][Checkpoint::METADATA_KEY]
        .as_str()
        .unwrap();
    let mut header: serde_json::Value = serde_json::from_str(meta).unwrap();
    header["config"]["hidden"] = serde_json::json!(hidden);
    outer["__metadata__"][Checkpoint::METADATA_KEY] = header.to_string().into();
    let text = serde_json::to_vec(&outer).unwrap();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}
