//! DAgger's takeover samples: the sample's history is the drive's, its target the expert's
//! answer from the drive's state; the replaced samples are drawn deterministically; the
//! config is checked.

use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::state::EgoState;
use gapsim_planner::features::{FeatureBuilder, FeatureConfig};
use gapsim_planner::train::dagger::{dagger_jobs, replace_rng, takeover_samples, DaggerConfig};
use gapsim_planner::train::stream::{epoch_jobs, reserved_seeds, StreamConfig};
use gapsim_planner::train::{Dataset, TrainConfig};

fn scenario() -> Scenario {
    generate(ScenarioType::HighMagnitudeSpeed, 7).unwrap()
}

/// The log's ego states from iteration 0 on, as a drive that followed the expert exactly.
fn log_drive(s: &Scenario) -> Vec<EgoState> {
    s.ego[s.history_frames..=s.history_frames + s.iterations].to_vec()
}

#[test]
fn a_drive_along_the_log_gives_the_log_s_samples_with_the_expert_s_future() {
    let s = scenario();
    let features = FeatureConfig::default();
    let drive = log_drive(&s);
    let t = takeover_samples(&s, s.history_frames, &drive, 40, &features).unwrap();
    // iterations 40, 80, 120 (150 + the 80 frames of future fit the log)
    assert_eq!((t.samples.len(), t.unclean()), (3, 0));
    let mut builder = FeatureBuilder::new(&s, features.clone()).unwrap();
    for (j, sample) in t.samples.iter().enumerate() {
        let frame = s.history_frames + 40 * (j + 1);
        let log = builder.from_log(&s, frame).unwrap();
        // the history (and so every input feature) is the log's
        assert_eq!(sample.origin, log.origin);
        assert_eq!(sample.current_state, log.current_state);
        assert_eq!(sample.agent_position, log.agent_position);
        assert_eq!(sample.map_point_position, log.map_point_position);
        // the future is the expert's from its logged (noisy) state: the log's course
        for f in [9, 39, 79] {
            let (a, _) = sample.target_at(0, f).unwrap();
            let (b, _) = log.target_at(0, f).unwrap();
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            assert!(
                d < 0.5,
                "frame {frame}, step {f}: {d} m from the log's future"
            );
        }
    }
}

#[test]
fn a_drive_that_drifted_right_is_taught_to_steer_back_left() {
    let s = scenario();
    let features = FeatureConfig::default();
    let mut drive = log_drive(&s);
    // from iteration 20 the drive drifts right, 1 m at iteration 40
    for (k, e) in drive.iter_mut().enumerate().skip(20) {
        let off = (k as f64 - 20.0).min(20.0) / 20.0;
        let (sin, cos) = e.heading.sin_cos();
        e.x += off * sin;
        e.y -= off * cos;
    }
    let t = takeover_samples(&s, s.history_frames, &drive[..=40], 40, &features).unwrap();
    assert_eq!((t.samples.len(), t.unclean()), (1, 0));
    let sample = &t.samples[0];
    // the sample's frame is the drifted state: the log's pose 1 m to its left
    let mut builder = FeatureBuilder::new(&s, features).unwrap();
    let log = builder.from_log(&s, s.history_frames + 40).unwrap();
    let (dx, dy) = (
        log.origin[0] - sample.origin[0],
        log.origin[1] - sample.origin[1],
    );
    let left = -dx * sample.origin[2].sin() + dy * sample.origin[2].cos();
    assert!((left - 1.0).abs() < 1e-6, "{left}");
    // its target starts where the drive is and ends back in the lane, about 1 m left
    let (near, _) = sample.target_at(0, 0).unwrap();
    assert!(near[1].abs() < 0.1, "0.1 s ahead: {} m across", near[1]);
    let (far, _) = sample.target_at(0, 79).unwrap();
    let (far_log, _) = log.target_at(0, 79).unwrap();
    // the log's own future seen from the drifted pose is 1 m further left than from the log
    assert!(
        (far[1] - (far_log[1] + 1.0)).abs() < 0.5,
        "8 s ahead: {} m across, the lane at {}",
        far[1],
        far_log[1] + 1.0
    );
}

#[test]
fn replaced_samples_are_drawn_from_the_seed_and_epoch() {
    let s = scenario();
    let features = FeatureConfig::default();
    let data = || Dataset::from_scenarios(&[&s], &features, 10).unwrap();
    let t = takeover_samples(&s, s.history_frames, &log_drive(&s), 30, &features).unwrap();
    let n = t.samples.len();
    let mut a = data();
    let before: Vec<[f64; 3]> = a.samples().iter().map(|x| x.origin).collect();
    let extra: Vec<_> = t
        .samples
        .iter()
        .map(|x| {
            let mut x = x.clone();
            x.origin[0] += 1000.0; // told apart from the log's samples
            x
        })
        .collect();
    assert_eq!(a.replace_some(extra.clone(), &mut replace_rng(3, 2)), n);
    assert_eq!(a.len(), before.len());
    let moved: Vec<usize> = (0..a.len())
        .filter(|&i| a.samples()[i].origin != before[i])
        .collect();
    assert_eq!(moved.len(), n, "{n} distinct samples replaced");
    assert!(moved.iter().all(|&i| a.samples()[i].origin[0] > 500.0));
    let mut b = data();
    b.replace_some(extra.clone(), &mut replace_rng(3, 2));
    let same = (0..a.len()).all(|i| a.samples()[i].origin == b.samples()[i].origin);
    assert!(same, "the same seed and epoch replace the same samples");
    let mut c = data();
    c.replace_some(extra.clone(), &mut replace_rng(3, 3));
    let same = (0..a.len()).all(|i| a.samples()[i].origin == c.samples()[i].origin);
    assert!(!same, "another epoch replaces others");
    // more takeovers than samples: every sample replaced, the surplus left out
    let mut tiny = Dataset::from_scenarios(&[&s], &features, 100).unwrap();
    let len = tiny.len();
    let many: Vec<_> = extra.iter().cycle().take(len + 3).cloned().collect();
    assert_eq!(tiny.replace_some(many, &mut replace_rng(0, 0)), len);
}

#[test]
fn dagger_scenarios_are_fresh_and_the_config_is_checked() {
    let reserved = reserved_seeds();
    let d = dagger_jobs(5, 2, 10, &reserved);
    assert_eq!(d.len(), 14 * 10);
    assert_eq!(d, dagger_jobs(5, 2, 10, &reserved));
    let train: std::collections::HashSet<u64> = epoch_jobs(5, 2, 80, &reserved)
        .iter()
        .map(|j| j.1)
        .collect();
    assert!(d
        .iter()
        .all(|j| !train.contains(&j.1) && !reserved.contains(&j.1)));
    assert_ne!(d, dagger_jobs(5, 3, 10, &reserved));

    let streamed = TrainConfig {
        stream: Some(StreamConfig::default()),
        dagger: Some(DaggerConfig::default()),
        ..TrainConfig::small()
    };
    streamed.validate().unwrap();
    let e = TrainConfig {
        stream: None,
        ..streamed.clone()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("dagger") && e.contains("--stream"), "{e}");
    for (config, want) in [
        (
            DaggerConfig {
                from_epoch: 0,
                ..DaggerConfig::default()
            },
            "from_epoch must be in 1..8",
        ),
        (
            DaggerConfig {
                from_epoch: 8,
                ..DaggerConfig::default()
            },
            "got 8",
        ),
        (
            DaggerConfig {
                per_type: 0,
                ..DaggerConfig::default()
            },
            "per_type must be in 1..=10000",
        ),
        (
            DaggerConfig {
                every: 0,
                ..DaggerConfig::default()
            },
            "every must be in 1..=150",
        ),
    ] {
        let e = TrainConfig {
            dagger: Some(config),
            ..streamed.clone()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains(want), "{e}");
    }
}
