//! PlanTF port tests: golden conformance, parameter count and names, weights round trip,
//! the SDE state dropout, padding robustness, ablation switches and a tiny overfit run.
//!
//! Tests that use torch's global generator (initialisation, training randomness) hold
//! [`serial`] so that concurrently running tests do not interleave their draws.

use std::collections::HashMap;
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

use gapsim_planner::conformance;
use gapsim_planner::model::sde::{state_dropout_mask, StateAttentionEncoder};
use gapsim_planner::model::{self, imitation_loss, load_weights, save_weights};
use gapsim_planner::{Batch, PlanTf, PlanTfConfig, PlannerError, Targets};
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

mod common;

const PAPER_PARAMETERS: i64 = 2_023_277;

static SERIAL: Mutex<()> = Mutex::new(());

/// Serialises the tests that draw from torch's global generator, and runs torch on one
/// thread (on a shared 2-core machine, two OpenMP threads per op are slower and far more
/// variable than one).
fn serial() -> MutexGuard<'static, ()> {
    let guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    tch::set_num_threads(1);
    guard
}

fn f32s(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.to_kind(Kind::Float).reshape([-1])).unwrap()
}

fn all_finite(t: &Tensor) -> bool {
    f32s(t).iter().all(|v| v.is_finite())
}

/// A synthetic, self-consistent batch: the ego drives along x with speed v, acceleration a
/// and yaw rate w; agents move with constant velocity; polygons are straight 2 m-spaced
/// lines. Targets follow the same motion models, so they are predictable from the inputs.
/// Scene 1 (when present) has an agent that appears late and leaves the future early.
fn synthetic_batch(b: i64, a: i64, m: i64, t: i64, f: i64) -> Batch {
    let o = (Kind::Float, Device::Cpu);
    let p = 20;
    let speed = Tensor::rand([b], o) * 8.0 + 2.0;
    let accel = Tensor::rand([b], o) - 0.5;
    let yaw_rate = (Tensor::rand([b], o) - 0.5) * 0.2;
    let tau_h = (Tensor::arange(t, o) - (t - 1) as f64) * 0.1; // (T), last 0
    let tau_f = (Tensor::arange(f, o) + 1.0) * 0.1; // (F)

    let pos0 = (Tensor::rand([b, a, 1, 2], o) - 0.5) * 60.0;
    let vel = (Tensor::rand([b, a, 1, 2], o) - 0.5) * 10.0;
    let ego_vel =
        Tensor::stack(&[speed.shallow_clone(), speed.zeros_like()], -1).reshape([b, 1, 2]);
    let _ = pos0.select(1, 0).zero_();
    vel.select(1, 0).copy_(&ego_vel);
    let position = &pos0 + &vel * tau_h.reshape([1, 1, t, 1]);
    let heading = vel
        .select(-1, 1)
        .atan2(&vel.select(-1, 0))
        .expand([b, a, t], false)
        .contiguous();
    let velocity = vel.expand([b, a, t, 2], false).contiguous();
    let shape = Tensor::from_slice(&[2.0f32, 4.5])
        .reshape([1, 1, 1, 2])
        .expand([b, a, t, 2], false)
        .contiguous();
    let category = Tensor::ones([b, a], o);
    let _ = category.select(1, 0).zero_();
    let valid = Tensor::ones([b, a, t], (Kind::Bool, Device::Cpu));
    let future_valid = Tensor::ones([b, a, f], (Kind::Bool, Device::Cpu));
    if b > 1 && a > 1 {
        let _ = valid.get(1).get(a - 1).narrow(0, 0, t / 2).fill_(0);
        let _ = future_valid
            .get(1)
            .get(a - 1)
            .narrow(0, f / 2, f - f / 2)
            .fill_(0);
    }

    let start = (Tensor::rand([b, m, 1, 2], o) - 0.5) * 100.0;
    let phi = (Tensor::rand([b, m, 1], o) - 0.5) * 6.0;
    let dir = Tensor::stack(&[phi.cos(), phi.sin()], -1); // (B, M, 1, 2)
    let normal = Tensor::stack(&[-phi.sin(), phi.cos()], -1);
    let k = Tensor::arange(p, o).reshape([1, 1, p, 1]) * 2.0;
    let centre_line = &start + &dir * &k; // (B, M, P, 2)
    let sides = Tensor::stack(
        &[
            centre_line.shallow_clone(),
            &centre_line + &normal * 1.8,
            &centre_line - &normal * 1.8,
        ],
        2,
    ); // (B, M, 3, P, 2)
    let vector = (&dir * 2.0)
        .unsqueeze(2)
        .expand([b, m, 3, p, 2], false)
        .contiguous();
    let orientation = phi.unsqueeze(2).expand([b, m, 3, p], false).contiguous();
    let mid = centre_line.select(2, p / 2);
    let polygon_center = Tensor::cat(&[mid, phi.shallow_clone()], -1);
    let map_valid = centre_line.abs().amax([-1], false).lt(60.0);
    let ints = |n: i64| Tensor::randint(n, [b, m], o);
    let has_speed = Tensor::rand([b, m], o).lt(0.5);
    let speed_limit = has_speed.to_kind(Kind::Float) * 12.0;

    let current_state = Tensor::stack(
        &[
            speed.zeros_like(),
            speed.zeros_like(),
            speed.zeros_like(),
            speed.shallow_clone(),
            accel.shallow_clone(),
            speed.zeros_like(),
            yaw_rate.shallow_clone(),
        ],
        1,
    );

    let tf = tau_f.reshape([1, f]);
    let ego_x = speed.reshape([b, 1]) * &tf + accel.reshape([b, 1]) * tf.square() * 0.5;
    let ego_y = (&speed * &yaw_rate).reshape([b, 1]) * tf.square() * 0.5;
    let ego_h = yaw_rate.reshape([b, 1]) * &tf;
    let ego = Tensor::stack(&[ego_x, ego_y, ego_h], -1).unsqueeze(1); // (B, 1, F, 3)
    let others = Tensor::cat(
        &[
            vel.narrow(1, 1, a - 1) * tau_f.reshape([1, 1, f, 1]),
            Tensor::zeros([b, a - 1, f, 1], o),
        ],
        -1,
    );
    let target = Tensor::cat(&[ego, others], 1);

    Batch {
        agent_position: position,
        agent_heading: heading,
        agent_velocity: velocity,
        agent_shape: shape,
        agent_category: category,
        agent_valid_mask: valid,
        map_point_position: sides,
        map_point_vector: vector,
        map_point_orientation: orientation,
        map_polygon_center: polygon_center,
        map_polygon_type: ints(3),
        map_polygon_on_route: Tensor::rand([b, m], o).lt(0.5),
        map_polygon_tl_status: ints(4),
        map_polygon_has_speed_limit: has_speed,
        map_polygon_speed_limit: speed_limit,
        map_valid_mask: map_valid,
        current_state,
        target: Some(Targets {
            target,
            valid: future_valid,
        }),
    }
}

/// Scenes `start .. start + n` of `b` (inputs only).
fn slice_batch(b: &Batch, start: i64, n: i64) -> Batch {
    let c = |t: &Tensor| t.narrow(0, start, n).copy();
    Batch {
        agent_position: c(&b.agent_position),
        agent_heading: c(&b.agent_heading),
        agent_velocity: c(&b.agent_velocity),
        agent_shape: c(&b.agent_shape),
        agent_category: c(&b.agent_category),
        agent_valid_mask: c(&b.agent_valid_mask),
        map_point_position: c(&b.map_point_position),
        map_point_vector: c(&b.map_point_vector),
        map_point_orientation: c(&b.map_point_orientation),
        map_polygon_center: c(&b.map_polygon_center),
        map_polygon_type: c(&b.map_polygon_type),
        map_polygon_on_route: c(&b.map_polygon_on_route),
        map_polygon_tl_status: c(&b.map_polygon_tl_status),
        map_polygon_has_speed_limit: c(&b.map_polygon_has_speed_limit),
        map_polygon_speed_limit: c(&b.map_polygon_speed_limit),
        map_valid_mask: c(&b.map_valid_mask),
        current_state: c(&b.current_state),
        target: None,
    }
}

fn outputs(out: &model::ModelOutput) -> [&Tensor; 4] {
    [
        &out.trajectory,
        &out.probability,
        &out.prediction,
        &out.output_trajectory,
    ]
}

#[test]
fn golden_fixtures_match_within_1e4() {
    let dir = common::plantf_fixtures();
    let _g = serial();
    let report = conformance::check(&dir).expect("conformance check runs");
    println!("{report}");
    let names: Vec<String> = report
        .cases
        .iter()
        .map(|c| {
            c.weights
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    for expected in [
        "plantf_seed1_weights.safetensors",
        "plantf_seed1_perturbed_weights.safetensors",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} not checked"
        );
    }
    for case in &report.cases {
        assert_eq!(case.outputs.len(), 4);
        for d in &case.outputs {
            assert!(
                d.within,
                "{}: {} differs by {:e}",
                case.weights.display(),
                d.name,
                d.max_abs_diff
            );
        }
        // Every intermediate of the fixture is recorded by the port and matches too.
        assert!(
            case.unmatched_intermediates.is_empty(),
            "{:?}",
            case.unmatched_intermediates
        );
        for d in &case.intermediates {
            assert!(
                d.within,
                "intermediate {} differs by {:e}",
                d.name, d.max_abs_diff
            );
        }
    }
    assert!(report.passed());
}

#[test]
fn paper_parameter_count_and_state_dict_names() {
    let _g = serial();
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &PlanTfConfig::paper()).unwrap();
    assert_eq!(net.num_parameters(), PAPER_PARAMETERS);
    let trainable: i64 = vs
        .trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum();
    assert_eq!(trainable, PAPER_PARAMETERS);
    let vars = vs.variables();
    assert_eq!(vars.len(), 218);
    let buffers: i64 = vars.values().map(|t| t.numel() as i64).sum::<i64>() - PAPER_PARAMETERS;
    assert_eq!(buffers, 770);
    for (name, shape) in [
        (
            "agent_encoder.history_encoder.levels.0.blocks.0.attn.rpb",
            vec![2, 5],
        ),
        (
            "agent_encoder.history_encoder.levels.2.blocks.1.attn.rpb",
            vec![8, 9],
        ),
        (
            "map_encoder.polygon_encoder.first_mlp.1.running_mean",
            vec![128],
        ),
        (
            "map_encoder.polygon_encoder.second_mlp.1.num_batches_tracked",
            vec![],
        ),
        (
            "agent_encoder.ego_state_emb.attn.in_proj_weight",
            vec![384, 128],
        ),
        ("agent_predictor.0.weight", vec![256, 128]),
        ("trajectory_decoder.pi.3.bias", vec![1]),
    ] {
        assert_eq!(vars[name].size(), shape, "{name}");
    }
    assert!(!vars.contains_key("agent_predictor.0.bias"));
    // Names and shapes are exactly the fixture's state_dict.
    {
        let dir = common::plantf_fixtures();
        let file =
            conformance::read_tensors(&dir.join("plantf_seed1_weights.safetensors")).unwrap();
        assert_eq!(file.len(), vars.len());
        for (name, t) in &file {
            let v = vars
                .get(name)
                .unwrap_or_else(|| panic!("network lacks {name}"));
            assert_eq!(v.size(), t.size(), "{name}");
            assert_eq!(v.kind(), t.kind(), "{name}");
        }
    }
}

#[test]
fn save_load_round_trip_is_bit_identical() {
    let _g = serial();
    let cfg = PlanTfConfig::paper();
    tch::manual_seed(11);
    let vs_a = nn::VarStore::new(Device::Cpu);
    let net_a = PlanTf::new(vs_a.root(), &cfg).unwrap();
    let batch = synthetic_batch(2, 5, 7, 21, 80);
    // Make the BatchNorm buffers non-trivial (training forward updates running stats).
    let _ = net_a.forward_t(&batch, true);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plantf.safetensors");
    save_weights(&vs_a, &path).unwrap();

    tch::manual_seed(12);
    let mut vs_b = nn::VarStore::new(Device::Cpu);
    let net_b = PlanTf::new(vs_b.root(), &cfg).unwrap();
    load_weights(&mut vs_b, &path).unwrap();
    let (va, vb) = (vs_a.variables(), vs_b.variables());
    for (name, t) in &va {
        assert!(t.equal(&vb[name]), "{name} differs after the round trip");
    }
    let nbt = &vb["map_encoder.polygon_encoder.first_mlp.1.num_batches_tracked"];
    assert_eq!(nbt.int64_value(&[]), 1);
    let (oa, ob) = tch::no_grad(|| {
        (
            net_a.forward_t(&batch, false),
            net_b.forward_t(&batch, false),
        )
    });
    for (x, y) in outputs(&oa).into_iter().zip(outputs(&ob)) {
        assert!(x.equal(y));
    }
}

#[test]
fn load_weights_reports_missing_extra_and_mismatched_keys() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    let mut vs = nn::VarStore::new(Device::Cpu);
    let _net = PlanTf::new(vs.root(), &PlanTfConfig::paper()).unwrap();
    save_weights(&vs, &good).unwrap();
    let named: Vec<(String, Tensor)> = Tensor::read_safetensors(&good).unwrap();

    let write = |name: &str, tensors: &[(String, Tensor)]| {
        let p = dir.path().join(name);
        Tensor::write_safetensors(tensors, &p).unwrap();
        p
    };
    let message = |e: PlannerError| match e {
        PlannerError::File { problem, .. } => problem,
        other => panic!("expected a File error, got {other}"),
    };

    let key = "encoder_blocks.1.mlp.fc1.weight";
    let missing: Vec<(String, Tensor)> = named
        .iter()
        .filter(|(k, _)| k != key)
        .map(|(k, t)| (k.clone(), t.shallow_clone()))
        .collect();
    let msg = message(load_weights(&mut vs, write("missing.safetensors", &missing)).unwrap_err());
    assert!(msg.contains(key) && msg.contains("missing"), "{msg}");

    let mut extra: Vec<(String, Tensor)> = named
        .iter()
        .map(|(k, t)| (k.clone(), t.shallow_clone()))
        .collect();
    extra.push((
        "model.unexpected".to_owned(),
        Tensor::zeros([3], (Kind::Float, Device::Cpu)),
    ));
    let msg = message(load_weights(&mut vs, write("extra.safetensors", &extra)).unwrap_err());
    assert!(
        msg.contains("model.unexpected") && msg.contains("unexpected"),
        "{msg}"
    );

    let shaped: Vec<(String, Tensor)> = named
        .iter()
        .map(|(k, t)| {
            let t = if k == key {
                Tensor::zeros([512, 64], (Kind::Float, Device::Cpu))
            } else {
                t.shallow_clone()
            };
            (k.clone(), t)
        })
        .collect();
    let msg = message(load_weights(&mut vs, write("shape.safetensors", &shaped)).unwrap_err());
    assert!(
        msg.contains(key) && msg.contains("[512, 64]") && msg.contains("[512, 128]"),
        "{msg}"
    );

    assert!(load_weights(&mut vs, dir.path().join("absent.safetensors")).is_err());
    load_weights(&mut vs, &good).unwrap();
}

#[test]
fn sde_masks_only_tokens_3_to_5_and_only_in_training() {
    let _g = serial();
    // The mask itself: many draws.
    tch::manual_seed(3);
    let n = 20_000;
    let mask = state_dropout_mask(n, 6, 0.75, true, Device::Cpu).expect("a training mask");
    assert_eq!(mask.size(), [n, 6]);
    let rate = mask.to_kind(Kind::Double).mean_dim(0, false, Kind::Double);
    let rate: Vec<f64> = Vec::try_from(rate).unwrap();
    for (i, r) in rate.iter().enumerate() {
        if i < 3 {
            assert_eq!(*r, 0.0, "token {i} was masked");
        } else {
            // sd of the rate is sqrt(0.75 * 0.25 / 20000) = 0.003
            assert!((r - 0.75).abs() < 0.015, "token {i} masked at rate {r}");
        }
    }
    // All of 3..5 are masked together at about 0.75^3 (independent draws).
    let all3 = mask
        .narrow(1, 3, 3)
        .all_dim(1, false)
        .to_kind(Kind::Double)
        .mean(Kind::Double)
        .double_value(&[]);
    assert!((all3 - 0.421875).abs() < 0.02, "{all3}");
    assert!(state_dropout_mask(n, 6, 0.75, false, Device::Cpu).is_none());
    assert!(state_dropout_mask(n, 3, 0.75, true, Device::Cpu).is_none());
    assert_eq!(
        state_dropout_mask(4, 4, 0.5, true, Device::Cpu)
            .unwrap()
            .size(),
        [4, 4]
    );

    // Through the encoder: with the same seed the same tokens are hidden, so changing a
    // hidden scalar leaves that row's output unchanged.
    let vs = nn::VarStore::new(Device::Cpu);
    let enc = StateAttentionEncoder::new(vs.root(), 6, 32, 0.75);
    let rows = 4000;
    let x = Tensor::randn([rows, 6], (Kind::Float, Device::Cpu));
    let changed_rows = |col: i64, train: bool| -> f64 {
        let x2 = x.copy();
        let _ = x2.select(1, col).g_add_scalar_(1.0);
        tch::manual_seed(99);
        let y1 = enc.forward_t(&x, train);
        tch::manual_seed(99);
        let y2 = enc.forward_t(&x2, train);
        let diff = (y1 - y2).abs().amax([1], false).gt(0.0);
        diff.to_kind(Kind::Double)
            .mean(Kind::Double)
            .double_value(&[])
    };
    for col in 0..3 {
        assert_eq!(
            changed_rows(col, true),
            1.0,
            "token {col} hidden in training"
        );
        assert_eq!(changed_rows(col, false), 1.0);
    }
    for col in 3..6 {
        let r = changed_rows(col, true);
        assert!(
            (r - 0.25).abs() < 0.03,
            "token {col}: {r} of rows see it in training"
        );
        assert_eq!(changed_rows(col, false), 1.0, "token {col} hidden in eval");
    }
    // Eval is deterministic.
    tch::manual_seed(1);
    let e1 = enc.forward_t(&x, false);
    tch::manual_seed(2);
    let e2 = enc.forward_t(&x, false);
    assert!(e1.equal(&e2));
    // The whole network in eval mode is deterministic too.
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &PlanTfConfig::paper()).unwrap();
    let batch = synthetic_batch(3, 4, 5, 21, 80);
    let (o1, o2) = tch::no_grad(|| (net.forward_t(&batch, false), net.forward_t(&batch, false)));
    for (p, q) in outputs(&o1).into_iter().zip(outputs(&o2)) {
        assert!(p.equal(q));
    }
}

/// Empties a batch's agent rows `rows` of scene `scene` (all invalid, garbage values, as
/// the original pipeline leaves them at invalid steps).
fn invalidate_agents(batch: &mut Batch, scene: i64, rows: std::ops::Range<i64>) {
    let n = rows.end - rows.start;
    let _ = batch
        .agent_valid_mask
        .get(scene)
        .narrow(0, rows.start, n)
        .fill_(0);
    let _ = batch
        .agent_position
        .get(scene)
        .narrow(0, rows.start, n)
        .fill_(-3.9e6);
    let _ = batch
        .agent_heading
        .get(scene)
        .narrow(0, rows.start, n)
        .fill_(2.5);
    if let Some(t) = &mut batch.target {
        let _ = t.valid.get(scene).narrow(0, rows.start, n).fill_(0);
        let _ = t.target.get(scene).narrow(0, rows.start, n).fill_(1e30);
    }
}

#[test]
fn padding_only_agents_and_polygons_stay_finite() {
    let _g = serial();
    tch::manual_seed(5);
    let cfg = PlanTfConfig::paper();
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &cfg).unwrap();

    let mut batch = synthetic_batch(3, 6, 5, 21, 80);
    // Scene 0: every agent but the ego is invalid; polygons 1..5 have no valid point.
    invalidate_agents(&mut batch, 0, 1..6);
    let _ = batch.map_valid_mask.get(0).narrow(0, 1, 4).fill_(0);
    // Scene 1: padding rows (zeros / false), an agent seen only at the last frame.
    invalidate_agents(&mut batch, 1, 4..6);
    let _ = batch.agent_position.get(1).narrow(0, 4, 2).fill_(0.0);
    let _ = batch.agent_valid_mask.get(1).get(3).fill_(0);
    let _ = batch.agent_valid_mask.get(1).get(3).get(20).fill_(1);
    // Scene 2: nothing valid at all (no valid ego, no valid point).
    invalidate_agents(&mut batch, 2, 0..6);
    let _ = batch.map_valid_mask.get(2).fill_(0);

    let check = |out: &model::ModelOutput, what: &str| {
        for t in outputs(out) {
            assert!(all_finite(t), "{what}: non-finite output");
        }
    };
    let out = tch::no_grad(|| net.forward_t(&batch, false));
    check(&out, "eval");
    assert_eq!(out.prediction.size(), [3, 5, 80, 2]);
    // Training forward and backward: finite loss and gradients.
    let out = net.forward_t(&batch, true);
    check(&out, "train");
    let loss = imitation_loss(&out, batch.target.as_ref().unwrap()).unwrap();
    assert!(all_finite(&loss.total), "loss");
    loss.total.backward();
    for (name, v) in vs.variables() {
        if v.requires_grad() {
            let g = v.grad();
            if g.defined() {
                assert!(all_finite(&g), "gradient of {name}");
            }
        }
    }

    // A whole batch without valid points nor other agents; A = 1 and M = 1.
    for (a, m) in [(1, 1), (2, 1), (1, 3)] {
        let mut batch = synthetic_batch(2, a, m, 21, 80);
        let _ = batch.map_valid_mask.fill_(0);
        if a > 1 {
            invalidate_agents(&mut batch, 0, 1..a);
        }
        let out = tch::no_grad(|| net.forward_t(&batch, false));
        check(&out, "tiny");
        assert_eq!(out.prediction.size(), [2, a - 1, 80, 2]);
        let out = net.forward_t(&batch, true);
        check(&out, "tiny train");
        let loss = imitation_loss(&out, batch.target.as_ref().unwrap()).unwrap();
        assert!(all_finite(&loss.total));
    }
}

#[test]
fn only_the_history_frames_are_read_and_any_batch_size_works() {
    let _g = serial();
    tch::manual_seed(8);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &PlanTfConfig::paper()).unwrap();
    let batch = synthetic_batch(3, 4, 6, 21, 80);
    // Training caches carry 101 frames; frames 21.. must not matter.
    let pad = |t: &Tensor, fill: f64| {
        let mut shape = t.size();
        shape[2] = 80;
        let tail = Tensor::full(shape.as_slice(), fill, (t.kind(), t.device()));
        Tensor::cat(&[t.shallow_clone(), tail], 2)
    };
    let mut long = slice_batch(&batch, 0, 3);
    long.agent_position = pad(&batch.agent_position, 7.0);
    long.agent_heading = pad(&batch.agent_heading, 1.0);
    long.agent_velocity = pad(&batch.agent_velocity, 3.0);
    long.agent_shape = pad(&batch.agent_shape, 9.0);
    long.agent_valid_mask = pad(&batch.agent_valid_mask, 1.0);
    let (a, b) = tch::no_grad(|| (net.forward_t(&batch, false), net.forward_t(&long, false)));
    for (x, y) in outputs(&a).into_iter().zip(outputs(&b)) {
        assert!(x.equal(y));
    }
    // Each scene alone gives (nearly) the same rows as the batch.
    for s in 0..3 {
        let one = slice_batch(&batch, s, 1);
        let o = tch::no_grad(|| net.forward_t(&one, false));
        let d = (&o.trajectory - a.trajectory.narrow(0, s, 1))
            .abs()
            .max()
            .double_value(&[]);
        assert!(d < 1e-5, "scene {s} alone differs by {d}");
    }
    // A malformed batch is an error, not a panic, through f_forward_t.
    let mut short = synthetic_batch(1, 2, 2, 21, 80);
    short.agent_position = short.agent_position.narrow(2, 0, 10);
    assert!(net.f_forward_t(&short, false).is_err());
}

/// Category values outside the embeddings (or not integers, or NaN) are errors naming the
/// input, the value and its index, before the forward (an out-of-range index used to panic
/// in the embedding lookup); the named-tensor entry point checks them too.
#[test]
fn out_of_range_categories_are_errors_naming_the_input() {
    let _g = serial();
    tch::manual_seed(13);
    let cfg = PlanTfConfig {
        dim: 32,
        encoder_depth: 1,
        num_heads: 4,
        ..PlanTfConfig::paper()
    };
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &cfg).unwrap();
    let good = synthetic_batch(2, 3, 4, 21, 80);
    net.f_forward_t(&good, false).unwrap();
    type Edit = fn(&Batch);
    let cases: [(Edit, &str, &str); 5] = [
        (
            |b| {
                let _ = b.agent_category.get(0).get(1).fill_(7.0);
            },
            "agent.category",
            "value 7 at [0, 1]",
        ),
        (
            |b| {
                let _ = b.agent_category.get(1).get(0).fill_(-1.0);
            },
            "agent.category",
            "value -1 at [1, 0]",
        ),
        (
            |b| {
                let _ = b.map_polygon_type.get(0).get(2).fill_(3.0);
            },
            "map.polygon_type",
            "value 3 at [0, 2]",
        ),
        (
            |b| {
                let _ = b.map_polygon_tl_status.get(1).get(3).fill_(f64::NAN);
            },
            "map.polygon_tl_status",
            "value NaN at [1, 3]",
        ),
        (
            |b| {
                let _ = b.map_polygon_tl_status.get(0).get(0).fill_(1.5);
            },
            "map.polygon_tl_status",
            "value 1.5 at [0, 0]",
        ),
    ];
    for (edit, field, value) in cases {
        let batch = slice_batch(&good, 0, 2);
        edit(&batch);
        let err = net.f_forward_t(&batch, false).unwrap_err().to_string();
        assert!(
            err.contains(&format!("batch field `{field}`: {value}")),
            "{field}: {err}"
        );
        let named: HashMap<String, Tensor> = model_inputs(&batch);
        let err = Batch::from_named(named).unwrap_err().to_string();
        assert!(err.contains(field) && err.contains(value), "{err}");
    }
}

/// The batch's input tensors by their original names.
fn model_inputs(batch: &Batch) -> HashMap<String, Tensor> {
    gapsim_planner::batch::FIELDS
        .iter()
        .zip(batch.inputs())
        .map(|((name, _, _), t)| (name.to_string(), t.shallow_clone()))
        .collect()
}

#[test]
fn ablation_switches_build_and_run() {
    let _g = serial();
    tch::manual_seed(21);
    let batch = synthetic_batch(2, 3, 4, 21, 80);
    for sc in 3..=6 {
        for (attn, ego_history) in [(true, false), (false, false), (true, true), (false, true)] {
            let cfg = PlanTfConfig {
                state_channel: sc,
                state_attn_encoder: attn,
                use_ego_history: ego_history,
                ..PlanTfConfig::paper()
            };
            let vs = nn::VarStore::new(Device::Cpu);
            let net = PlanTf::new(vs.root(), &cfg).unwrap();
            let vars: HashMap<String, Tensor> = vs.variables();
            if attn {
                assert_eq!(
                    vars["agent_encoder.ego_state_emb.pos_embed"].size(),
                    [1, sc, 128]
                );
                assert!(vars.contains_key(&format!(
                    "agent_encoder.ego_state_emb.linears.{}.weight",
                    sc - 1
                )));
                assert!(
                    !vars.contains_key(&format!("agent_encoder.ego_state_emb.linears.{sc}.weight"))
                );
            } else {
                assert_eq!(
                    vars["agent_encoder.ego_state_emb.0.weight"].size(),
                    [128, sc]
                );
                assert_eq!(
                    vars["agent_encoder.ego_state_emb.2.weight"].size(),
                    [128, 128]
                );
            }
            for train in [false, true] {
                let out = net.forward_t(&batch, train);
                for t in outputs(&out) {
                    assert!(all_finite(t));
                }
            }
            // The ego token depends on the ego history only with use_ego_history.
            let moved = synthetic_batch(1, 3, 4, 21, 80);
            let base = tch::no_grad(|| net.forward_t(&moved, false)).trajectory;
            let _ = moved
                .agent_velocity
                .get(0)
                .get(0)
                .narrow(0, 0, 10)
                .g_add_scalar_(1.0);
            let after = tch::no_grad(|| net.forward_t(&moved, false)).trajectory;
            assert_eq!(
                !base.equal(&after),
                ego_history,
                "sc {sc} attn {attn} ego_history {ego_history}"
            );
        }
    }
    let bad = PlanTfConfig {
        state_channel: 7,
        ..PlanTfConfig::paper()
    };
    let vs = nn::VarStore::new(Device::Cpu);
    assert!(PlanTf::new(vs.root(), &bad).is_err());
}

#[test]
fn tiny_network_overfits_eight_samples() {
    let _g = serial();
    let start = Instant::now();
    tch::manual_seed(42);
    let cfg = PlanTfConfig {
        dim: 32,
        encoder_depth: 2,
        num_heads: 4,
        future_steps: 20,
        num_modes: 3,
        // Keep the full training path (BatchNorm batch statistics, DropPath, SDE) but at
        // rates that let 8 samples be memorised.
        drop_path: 0.05,
        state_dropout: 0.1,
        ..PlanTfConfig::paper()
    };
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PlanTf::new(vs.root(), &cfg).unwrap();
    let batch = synthetic_batch(8, 4, 6, 21, cfg.future_steps);
    let targets = batch.target.as_ref().unwrap();
    let mut opt = nn::AdamW::default().build(&vs, 3e-3).unwrap();
    let steps = 150;
    let mut first = f64::NAN;
    let mut last = Vec::new();
    for step in 0..steps {
        let out = net.forward_t(&batch, true);
        let loss = imitation_loss(&out, targets).unwrap();
        let v = loss.total.double_value(&[]);
        assert!(v.is_finite(), "step {step}: loss {v}");
        if step == 0 {
            first = v;
        }
        if step >= steps - 10 {
            last.push(v);
        }
        opt.zero_grad();
        loss.total.backward();
        opt.step();
    }
    let final_loss = last.iter().sum::<f64>() / last.len() as f64;
    let eval = tch::no_grad(|| net.forward_t(&batch, false));
    let eval_loss = imitation_loss(&eval, targets)
        .unwrap()
        .total
        .double_value(&[]);
    let metrics = model::ego_metrics(&eval, targets);
    println!(
        "overfit: initial loss {first:.3}, final (train, mean of last 10) {final_loss:.3}, \
         eval {eval_loss:.3}, minADE {:.3} m, minFDE {:.3} m, MR {:.2}, {:.1} s",
        metrics.min_ade,
        metrics.min_fde,
        metrics.miss_rate,
        start.elapsed().as_secs_f64()
    );
    // Initial loss: ~ln(3) cross-entropy plus metre-scale regression errors. Memorising 8
    // samples must remove most of it: below 20 % of the initial value.
    assert!(final_loss < 0.2 * first, "loss {first} -> {final_loss}");
    assert!(eval_loss.is_finite());
    assert_eq!(metrics.samples, 8);
}
