//! Imitation training end to end on a tiny network: a checkpoint gives the planner the
//! trainer's exact plans, and resuming equals an uninterrupted run.

use gapsim_env::planner::BatchPlanner;
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::sim::{Episode, SimMode};
use gapsim_env::trajectory::Trajectory;
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::plantf::{plantf_planner, PlanTfNetwork};
use gapsim_planner::train::{Dataset, TrainConfig, Trainer};
use gapsim_planner::PlanTfConfig;
use std::sync::Mutex;

mod common;
use tch::Device;

/// Torch's global generator and thread count are shared: one test at a time.
static TORCH: Mutex<()> = Mutex::new(());

fn tiny() -> TrainConfig {
    TrainConfig {
        model: PlanTfConfig {
            dim: 16,
            encoder_depth: 1,
            num_heads: 2,
            num_modes: 2,
            ..PlanTfConfig::paper()
        },
        epochs: 3,
        batch_size: 8,
        warmup_epochs: 1,
        sample_every: 25,
        ..TrainConfig::small()
    }
}

fn scenarios() -> Vec<Scenario> {
    vec![
        generate(ScenarioType::FollowingLaneWithLead, 1).unwrap(),
        generate(ScenarioType::StartingRightTurn, 2).unwrap(),
    ]
}

#[test]
fn a_checkpoint_plans_exactly_as_the_trainer_and_resume_equals_one_run() {
    let _guard = TORCH.lock().unwrap_or_else(|e| e.into_inner());
    tch::set_num_threads(1);
    let s = scenarios();
    let refs: Vec<&Scenario> = s.iter().collect();
    let config = tiny();
    let data = Dataset::from_scenarios(&refs, &config.features, config.sample_every).unwrap();
    assert!(data.len() >= 8, "{} samples", data.len());
    let dir = tempfile::tempdir().unwrap();

    // three epochs in one go
    let mut full = Trainer::new(config.clone(), Device::Cpu).unwrap();
    let mut losses = Vec::new();
    for _ in 0..3 {
        let e = full.train_epoch(&data, &mut |_, _, _| {}).unwrap();
        losses.push(e.loss);
        full.record(e, None);
    }
    // one epoch, save, resume, two more
    let mut part = Trainer::new(config, Device::Cpu).unwrap();
    let e = part.train_epoch(&data, &mut |_, _, _| {}).unwrap();
    part.record(e, None);
    let ckpt = dir.path().join("run.safetensors");
    part.save(&ckpt).unwrap();
    let mut resumed = Trainer::resume(&WeightsFile::read(&ckpt).unwrap(), Device::Cpu).unwrap();
    assert_eq!(resumed.state().epochs_done, 1);
    for _ in 0..2 {
        let e = resumed.train_epoch(&data, &mut |_, _, _| {}).unwrap();
        resumed.record(e, None);
    }
    // the same epochs, steps and statistics (timings aside)
    let untimed = |t: &Trainer| {
        let mut s = t.state().clone();
        for (e, _) in &mut s.history {
            e.samples_per_s = 0.0;
        }
        s
    };
    assert_eq!(untimed(&resumed), untimed(&full));
    let a = full.var_store().variables();
    let b = resumed.var_store().variables();
    assert_eq!(a.len(), b.len());
    for (name, t) in &a {
        assert!(t.equal(&b[name]), "{name} differs after resume");
    }

    // the checkpoint as a planner: the same plan as the trainer's network
    let final_ckpt = dir.path().join("final.safetensors");
    full.save(&final_ckpt).unwrap();
    let file = WeightsFile::read(&final_ckpt).unwrap();
    assert!(file.is_gapsim_checkpoint());
    let loaded = PlanTfNetwork::from_file(&file).unwrap();
    let sample: Vec<_> = data.samples().iter().take(4).collect();
    let batch = gapsim_planner::collate(&sample);
    let ours = tch::no_grad(|| full.model().forward_t(&batch, false));
    let theirs = tch::no_grad(|| loaded.model().forward_t(&batch, false));
    assert!(ours.output_trajectory.equal(&theirs.output_trajectory));
    assert!(ours.probability.equal(&theirs.probability));

    // and in simulation: two planners from the file plan identically
    let mut p1 = plantf_planner(&file).unwrap();
    let mut p2 = plantf_planner(&file).unwrap();
    let mut episode = Episode::new();
    episode
        .reset(&s[0], SimMode::ClosedLoopNonReactive, 10, None, false)
        .unwrap();
    let mut other = Trajectory::default();
    let (input, out) = episode.planner_io(&s[0]);
    p1.plan_batch(std::slice::from_ref(&input), &mut [out])
        .unwrap();
    p2.plan_batch(std::slice::from_ref(&input), &mut [&mut other])
        .unwrap();
    assert_eq!(episode.trajectory().states(), other.states());
    assert_eq!(other.len(), 81);
}

#[test]
fn resuming_a_weights_file_without_training_state_is_an_error() {
    let _guard = TORCH.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let fixtures = common::plantf_fixtures().join("plantf_seed1_weights.safetensors");
    let file = WeightsFile::read(&fixtures).unwrap();
    let err = Trainer::resume(&file, Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("not a training checkpoint"), "{err}");
    // a truncated file names itself
    let bytes = std::fs::read(&fixtures).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..1000]).unwrap();
    let err = WeightsFile::read(&cut).err().unwrap().to_string();
    assert!(err.contains("cut.safetensors"), "{err}");
}

/// The batch size and the feature sizes are bounded before any sample is built.
#[test]
fn training_sizes_are_bounded() {
    use gapsim_planner::train::MAX_TRAIN_BATCH;
    for n in [0, MAX_TRAIN_BATCH + 1] {
        let e = TrainConfig {
            batch_size: n,
            ..tiny()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("batch_size") && e.contains(&format!("is {n}, expected 1 to 1024")),
            "{e}"
        );
    }
    TrainConfig {
        batch_size: MAX_TRAIN_BATCH,
        ..tiny()
    }
    .validate()
    .unwrap();
    let features = |points_per_side: usize, history_steps: usize| {
        let mut c = tiny();
        c.features.points_per_side = points_per_side;
        c.features.history_steps = history_steps;
        c.validate().map_err(|e| e.to_string())
    };
    let e = features(1001, 21).unwrap_err();
    assert!(
        e.contains("points_per_side") && e.contains("2 to 1000, got 1001"),
        "{e}"
    );
    let e = features(20, usize::MAX).unwrap_err();
    assert!(e.contains("history_steps") && e.contains("1 to 101"), "{e}");
}
