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
use gapsim_planner::features::{FeatureBuilder, FeatureConfig};
use gapsim_planner::neural::{NeuralPlanner, PlanNetwork};
use gapsim_planner::plantf::{PlanTfNetwork, MAX_BATCH};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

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
    let mut episodes: Vec<Episode> = chosen
        .iter()
        .map(|s| {
            let mut e = Episode::new();
            e.reset(s, SimMode::OpenLoop, 0, None, false).map(|_| e)
        })
        .collect::<Result<_, _>>()?;
    let mut batch_ms = Vec::new();
    for k in 0..steps {
        for (e, s) in episodes.iter_mut().zip(&chosen) {
            if e.is_over() {
                e.reset(s, SimMode::OpenLoop, 0, None, false)?;
            }
        }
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
        for (e, s) in episodes.iter_mut().zip(&chosen) {
            let next = s.ego[e.frame() + 1];
            e.accept_plan(s)?;
            e.advance(s, next)?;
        }
    }
    let (b_mean, _, _) = stats(batch_ms);
    let throughput = batch as f64 / (b_mean * 1e-3);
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
    }
    Ok(ExitCode::SUCCESS)
}
