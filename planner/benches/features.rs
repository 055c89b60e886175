//! The PlanTF feature builder on a generated scenario: the per-step build the simulator
//! calls every 0.1 s (history buffer -> ego-frame arrays), the map part alone, the one-off
//! map cache, a training sample from the log and the collation of a batch of 32.

use criterion::{criterion_group, criterion_main, Criterion};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::ScenarioType;
use gapsim_env::sim::{Episode, SimMode};
use gapsim_planner::features::{collate, FeatureBuilder, FeatureConfig, MapCache, SceneFeatures};

fn features(c: &mut Criterion) {
    let scenario = generate(ScenarioType::StartingLeftTurn, 7).expect("generated scenario");
    let config = FeatureConfig::default();
    let mut builder = FeatureBuilder::new(&scenario, config.clone()).expect("builder");
    let mut episode = Episode::new();
    episode
        .reset(&scenario, SimMode::OpenLoop, 40, None, false)
        .expect("episode");
    let mut out = SceneFeatures::default();
    {
        let (input, _) = episode.planner_io(&scenario);
        builder.build_into(&input, &mut out);
    }
    println!(
        "scenario {}: {} lanes, {} crosswalks, {} agents; scene A {} M {}",
        scenario.name,
        scenario.map.lanes.len(),
        scenario.map.crosswalks.len(),
        scenario.agents.len(),
        out.agents,
        out.polygons
    );
    let mut group = c.benchmark_group("features");
    group.bench_function("build_step", |b| {
        let (input, _) = episode.planner_io(&scenario);
        b.iter(|| builder.build_into(&input, &mut out))
    });
    let frame = scenario.history_frames + 40;
    group.bench_function("from_log", |b| {
        b.iter(|| builder.from_log(&scenario, frame).expect("sample"))
    });
    group.bench_function("map_cache_new", |b| {
        b.iter(|| MapCache::new(&scenario.map, &scenario.route, config.points_per_side))
    });
    let samples: Vec<SceneFeatures> = (0..32)
        .map(|k| builder.from_log(&scenario, frame + k).expect("sample"))
        .collect();
    let refs: Vec<&SceneFeatures> = samples.iter().collect();
    group.bench_function("collate_32", |b| b.iter(|| collate(&refs)));
    group.finish();
}

criterion_group!(benches, features);
criterion_main!(benches);
