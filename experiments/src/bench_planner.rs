//! `gapsim bench planner`: PlanTF planning latency per step for one scenario (feature
//! building + inference + conversion to a trajectory) and throughput batched over many
//! scenarios, on the CPU.

use anyhow::Result;
use gapsim_env::planner::{BatchPlanner, PlannerInput};
use gapsim_env::scenario::Scenario;
use gapsim_env::sim::{Episode, SimMode};
use gapsim_env::trajectory::Trajectory;
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::config::PlanTfConfig;
use gapsim_planner::features::{collate, FeatureBuilder, FeatureConfig};
use gapsim_planner::neural::{NeuralPlanner, PlanNetwork};
use gapsim_planner::plan::poses_to_trajectory;
use gapsim_planner::plantf::{PlanTfNetwork, MAX_BATCH};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Restarts (open loop, from iteration 0) the episodes that reached their scenario's end.
fn restart_finished(episodes: &mut [Episode], scenarios: &[&Scenario]) -> Result<()> {
    for (e, s) in episodes.iter_mut().zip(scenarios) {
        if e.is_over() {
            e.reset(s, SimMode::OpenLoop, 0, None, false)?;
        }
    }
    Ok(())
}

/// Accepts each episode's plan and moves it to its logged next state (open loop).
fn advance(episodes: &mut [Episode], scenarios: &[&Scenario]) -> Result<()> {
    for (e, s) in episodes.iter_mut().zip(scenarios) {
        let next = s.ego[e.frame() + 1];
        e.accept_plan(s)?;
        e.advance(s, next)?;
    }
    Ok(())
}

/// Fresh open-loop episodes of `scenarios`.
fn episodes_of(scenarios: &[&Scenario]) -> Result<Vec<Episode>> {
    Ok(scenarios
        .iter()
        .map(|s| {
            let mut e = Episode::new();
            e.reset(s, SimMode::OpenLoop, 0, None, false).map(|_| e)
        })
        .collect::<Result<_, _>>()?)
}

/// Percentiles of a sample of durations [ms].
fn stats(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    (ms.iter().sum::<f64>() / ms.len() as f64, at(0.5), at(0.95))
}

/// `gapsim bench planner`.
pub fn bench_planner(
    scenarios: Vec<Scenario>,
    weights: Option<PathBuf>,
    batch: usize,
    steps: usize,
    threads: Option<i32>,
    json: bool,
) -> Result<ExitCode> {
    if let Some(t) = threads {
        tch::set_num_threads(t);
    }
    let net = || -> Result<PlanTfNetwork> {
        Ok(match &weights {
            Some(p) => PlanTfNetwork::from_file(&WeightsFile::read(p)?)?,
            None => {
                tch::manual_seed(0);
                PlanTfNetwork::new(&PlanTfConfig::paper(), FeatureConfig::default())?
            }
        })
    };
    let params = net()?.model().num_parameters();
    let features = net()?.feature_config().clone();
    let steps = steps.max(2);
    let batch = batch.clamp(1, scenarios.len());

    // one scenario: per-step latency, and the feature builder alone
    let s = &scenarios[0];
    let mut planner = NeuralPlanner::new(net()?, MAX_BATCH);
    let mut builder = FeatureBuilder::new(s, features.clone())?;
    let mut episode = Episode::new();
    episode.reset(s, SimMode::OpenLoop, 0, None, false)?;
    let (mut total_ms, mut feature_ms) = (Vec::new(), Vec::new());
    let mut tokens = (0usize, 0usize);
    for k in 0..steps {
        if episode.is_over() {
            episode.reset(s, SimMode::OpenLoop, 0, None, false)?;
        }
        let (input, out) = episode.planner_io(s);
        let t = Instant::now();
        let scene = builder.build(&input);
        let f = t.elapsed().as_secs_f64() * 1e3;
        tokens = (scene.agents, scene.polygons);
        let t = Instant::now();
        planner.plan_batch(std::slice::from_ref(&input), &mut [out])?;
        let total = t.elapsed().as_secs_f64() * 1e3;
        if k > 0 {
            // the first call builds the scenario's map cache and warms libtorch up
            feature_ms.push(f);
            total_ms.push(total);
        }
        let next = s.ego[episode.frame() + 1];
        episode.accept_plan(s)?;
        episode.advance(s, next)?;
    }
    let (mean, p50, p95) = stats(total_ms);
    let (f_mean, _, _) = stats(feature_ms);

    // batched: `batch` scenarios planned in one call per step
    let chosen: Vec<&Scenario> = scenarios.iter().take(batch).collect();
    let mut planner = NeuralPlanner::new(net()?, batch.max(MAX_BATCH));
    let mut episodes = episodes_of(&chosen)?;
    let mut batch_ms = Vec::new();
    for k in 0..steps {
        restart_finished(&mut episodes, &chosen)?;
        let (inputs, mut refs): (Vec<PlannerInput>, Vec<&mut Trajectory>) = episodes
            .iter_mut()
            .zip(&chosen)
            .map(|(e, s)| e.planner_io(s))
            .unzip();
        let t = Instant::now();
        planner.plan_batch(&inputs, &mut refs)?;
        if k > 0 {
            batch_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        drop((inputs, refs));
        advance(&mut episodes, &chosen)?;
    }
    let (b_mean, _, _) = stats(batch_ms);
    let throughput = batch as f64 / (b_mean * 1e-3);
    let profile = stage_profile(&chosen, &net()?, &features, steps)?;
    let threads = tch::get_num_threads();
    if json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "planner",
                "planner": "plantf",
                "parameters": params,
                "torch_threads": threads,
                "single": {"scenario": s.name, "agents": tokens.0, "polygons": tokens.1,
                           "mean_ms": mean, "p50_ms": p50, "p95_ms": p95, "features_ms": f_mean},
                "batched": {"scenarios": batch, "step_ms": b_mean, "scenario_steps_per_s": throughput},
                "stages_ms_per_scenario": profile.iter().map(|(n, ms)| serde_json::json!({"stage": n, "ms": ms})).collect::<Vec<_>>(),
            })
        );
    } else {
        println!(
            "PlanTF ({params} parameters), CPU, {threads} torch threads, {} timed steps",
            steps - 1
        );
        println!(
            "  one scenario ({}: {} agent rows, {} polygons): {mean:.1} ms per step (median {p50:.1}, p95 {p95:.1}); features {f_mean:.2} ms",
            s.name, tokens.0, tokens.1
        );
        println!(
            "  {batch} scenarios batched: {b_mean:.1} ms per step = {throughput:.0} scenario-steps/s ({:.2} ms per scenario)",
            b_mean / batch as f64
        );
        let total: f64 = profile.iter().map(|(_, ms)| ms).sum();
        println!("  by stage, batched (ms per scenario-step, share of {total:.2} ms):");
        for (name, ms) in &profile {
            println!("    {name:<28} {ms:>7.3}  {:>5.1} %", 100.0 * ms / total);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Where a batched planning step goes: the batch of `scenarios` planned `steps` times
/// stage by stage (features, collation, each stage of the network, the conversion of
/// poses to a trajectory), as `NeuralPlanner::plan_batch` runs them; mean milliseconds
/// per scenario-step of each stage, the first step left out.
fn stage_profile(
    scenarios: &[&Scenario],
    net: &PlanTfNetwork,
    features: &FeatureConfig,
    steps: usize,
) -> Result<Vec<(&'static str, f64)>> {
    let mut builders = scenarios
        .iter()
        .map(|s| FeatureBuilder::new(s, features.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let mut episodes = episodes_of(scenarios)?;
    let (mut global, mut states) = (Vec::new(), Vec::new());
    let mut sums: Vec<(&'static str, f64)> = Vec::new();
    let mut add = |k: usize, i: usize, name: &'static str, seconds: f64| {
        if k == 0 {
            return;
        }
        if sums.len() <= i {
            sums.push((name, 0.0));
        }
        sums[i].1 += seconds;
    };
    for k in 0..steps {
        restart_finished(&mut episodes, scenarios)?;
        let (inputs, mut outs): (Vec<PlannerInput>, Vec<&mut Trajectory>) = episodes
            .iter_mut()
            .zip(scenarios)
            .map(|(e, s)| e.planner_io(s))
            .unzip();
        let t = Instant::now();
        let scenes: Vec<_> = builders
            .iter_mut()
            .zip(&inputs)
            .map(|(b, input)| b.build(input))
            .collect();
        add(k, 0, "features", t.elapsed().as_secs_f64());
        let t = Instant::now();
        let batch = collate(&scenes.iter().collect::<Vec<_>>());
        add(k, 1, "collate", t.elapsed().as_secs_f64());
        let (out, stages) = tch::no_grad(|| net.model().forward_timed(&batch))?;
        for (j, (name, seconds)) in stages.iter().enumerate() {
            add(k, 2 + j, name, *seconds);
        }
        let n = 2 + stages.len();
        let t = Instant::now();
        let size = out.output_trajectory.size();
        let flat: Vec<f32> = Vec::try_from(out.output_trajectory.flatten(0, -1))?;
        let per_scene = (size[1] * 3) as usize;
        for ((chunk, input), out) in flat
            .chunks_exact(per_scene)
            .zip(&inputs)
            .zip(outs.iter_mut())
        {
            let poses: Vec<[f32; 3]> = chunk.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
            poses_to_trajectory(
                "plantf",
                input.ego_history,
                &poses,
                &mut global,
                &mut states,
                out,
            )?;
        }
        add(k, n, "poses_to_trajectory", t.elapsed().as_secs_f64());
        drop((inputs, outs));
        advance(&mut episodes, scenarios)?;
    }
    let per = 1e3 / ((steps - 1) * scenarios.len()) as f64;
    Ok(sums.into_iter().map(|(n, s)| (n, s * per)).collect())
}
