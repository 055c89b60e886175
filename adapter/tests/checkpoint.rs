//! Checkpoint round trip and bad files.

mod common;

use gapsim_adapter::{Checkpoint, InferencePolicy, PpoConfig, Trainer};

const LAYOUT: &str = "toy: position - target";

/// A trainer after eight updates (a normaliser and weights far from their initial values).
fn trained() -> Trainer {
    let mut trainer = Trainer::new(common::toy_config(1_000_000), 1, 1).unwrap();
    let mut env = common::toy_env();
    for _ in 0..8 {
        trainer.update(&mut env).unwrap();
    }
    trainer
}

/// An InferencePolicy loaded from the checkpoint gives bit-identical actions to the live
/// trainer, over a sweep of observations that includes clipped ones, and keeps the
/// layout and metadata; saving over an existing checkpoint leaves no temporary file.
#[test]
fn round_trip_gives_bit_identical_actions() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.safetensors");
    let meta = serde_json::json!({"git": "abc123", "env": {"num_envs": 32}});
    let trainer = trained();
    trainer
        .save(&path, "old layout", &serde_json::Value::Null)
        .unwrap();
    trainer.save(&path, LAYOUT, &meta).unwrap();
    let files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(files, ["policy.safetensors"]);

    let policy = InferencePolicy::load(&path, LAYOUT).unwrap();
    assert_eq!((policy.obs_size(), policy.action_size()), (1, 1));
    assert_eq!(policy.observation_layout(), LAYOUT);
    assert_eq!(policy.meta(), &meta);
    let n = 401;
    let obs: Vec<f32> = (0..n).map(|i| (i as f32 - 200.0) / 50.0).collect();
    let (mut live, mut loaded) = (vec![0.0; n], vec![0.0; n]);
    trainer.mean_action(&obs, n, &mut live).unwrap();
    policy.act(&obs, n, &mut loaded).unwrap();
    assert_eq!(
        live.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        loaded.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert!(live.contains(&1.0) && live.contains(&-1.0) && live.iter().any(|x| x.abs() < 1.0));

    // Shapes are checked.
    let err = policy
        .act(&obs, n + 1, &mut loaded)
        .unwrap_err()
        .to_string();
    assert_eq!(err, "observation values: expected 402, got 401");
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nowhere.safetensors");
    let err = InferencePolicy::load(&path, LAYOUT)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains(&path.display().to_string()) && err.contains("No such file"),
        "{err}"
    );
}

/// Garbage bytes, a truncated checkpoint and a safetensors file without our header are
/// errors naming the file, not panics.
#[test]
fn corrupt_files_are_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    trained()
        .save(&good, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(
        &garbage,
        (0..5000u32)
            .map(|i| (i * 7919 % 251) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() - 10]).unwrap();
    let empty = dir.path().join("empty.safetensors");
    std::fs::write(&empty, b"").unwrap();
    for path in [&garbage, &truncated, &empty] {
        let err = Trainer::load(path, LAYOUT).err().unwrap().to_string();
        assert!(err.contains(&path.display().to_string()), "{err}");
        assert!(err.contains("not a valid safetensors file"), "{err}");
    }

    // Valid safetensors files with a damaged header: the same bytes with one value
    // replaced by another of the same length.
    for (from, to, problem) in [
        (r#"\"obs_size\":1"#, r#"\"obs_size\":x"#, "invalid header"),
        (
            "checkpoint/1",
            "checkpoint/9",
            "format `gapsim-adapter-checkpoint/9`",
        ),
    ] {
        let at = bytes
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap();
        let mut damaged_bytes = bytes.clone();
        damaged_bytes[at..at + from.len()].copy_from_slice(to.as_bytes());
        let damaged = dir.path().join("damaged.safetensors");
        std::fs::write(&damaged, damaged_bytes).unwrap();
        let err = Trainer::load(&damaged, LAYOUT).err().unwrap().to_string();
        assert!(
            err.contains(&damaged.display().to_string()) && err.contains(problem),
            "{err}"
        );
    }
}

#[test]
fn wrong_layout_is_an_error_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.safetensors");
    trained()
        .save(&path, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    for err in [
        InferencePolicy::load(&path, "other layout")
            .err()
            .unwrap()
            .to_string(),
        Trainer::load(&path, "other layout")
            .err()
            .unwrap()
            .to_string(),
    ] {
        assert!(
            err.contains(LAYOUT) && err.contains("other layout"),
            "{err}"
        );
        assert!(err.contains(&path.display().to_string()), "{err}");
    }
}

/// Tensors that do not fit the network the header describes are errors naming the
/// tensor and both shapes.
#[test]
fn shape_mismatch_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small.safetensors");
    trained()
        .save(&small, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    let checkpoint = Checkpoint::read(&small, LAYOUT).unwrap();
    let mut header = checkpoint.header.clone();
    header.config = PpoConfig {
        hidden: vec![32, 64],
        ..header.config
    };
    let tensors: Vec<_> = checkpoint
        .tensors()
        .iter()
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    let wrong = dir.path().join("wrong.safetensors");
    Checkpoint::write(&wrong, &header, &tensors).unwrap();
    let err = InferencePolicy::load(&wrong, LAYOUT)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("tensor `actor.hidden.0.bias` has shape [64], the config implies [32]"),
        "{err}"
    );
}

/// A header whose `hidden` sizes exceed the bounds (at most 8 layers of at most 4096 units)
/// is refused at once with an error naming the file and the field: a corrupt
/// `hidden: [50000, 50000]` used to make the loader build (and allocate) the network first.
#[test]
fn oversized_hidden_layers_are_refused_before_building() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    trained()
        .save(&good, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    let checkpoint = Checkpoint::read(&good, LAYOUT).unwrap();
    let tensors: Vec<_> = checkpoint
        .tensors()
        .iter()
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    // the small cases first: without the bound they fail later, on a tensor's shape
    for (hidden, problem) in [
        (vec![4097, 64], "layer 0 has 4097 units, expected 1 to 4096"),
        (vec![16; 9], "has 9 layers, at most 8"),
        (vec![50_000, 50_000], "layer 0 has 50000 units"),
    ] {
        let mut header = checkpoint.header.clone();
        header.config.hidden = hidden;
        let bad = dir.path().join("bad.safetensors");
        Checkpoint::write(&bad, &header, &tensors).unwrap();
        for err in [
            InferencePolicy::load(&bad, LAYOUT)
                .err()
                .unwrap()
                .to_string(),
            Trainer::load(&bad, LAYOUT).err().unwrap().to_string(),
        ] {
            assert!(
                err.contains(&bad.display().to_string())
                    && err.contains("`hidden`")
                    && err.contains(problem),
                "{err}"
            );
        }
    }
}

/// The weights are plain safetensors: tch's own `VarStore::load` reads them (skipping
/// Adam's tensors) into variables of the same names.
#[test]
fn weights_load_into_a_plain_var_store() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.safetensors");
    let trainer = trained();
    trainer
        .save(&path, LAYOUT, &serde_json::Value::Null)
        .unwrap();
    let mut vs = tch::nn::VarStore::new(tch::Device::Cpu);
    let params = trainer.policy().named_parameters();
    for (name, tensor) in &params {
        let (dirs, leaf) = name.rsplit_once('.').unwrap();
        let path = dirs.split('.').fold(vs.root(), |p, part| p / part);
        let _ = path.zeros(leaf, &tensor.size());
    }
    vs.load(&path).unwrap();
    let loaded = vs.variables();
    assert_eq!(loaded.len(), params.len());
    for (name, tensor) in &params {
        assert!(loaded[name].equal(tensor), "{name}");
    }
}
