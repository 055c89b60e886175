//! Criterion benchmarks of the map queries the metrics call every step, on a generated
//! 4-way intersection scenario: lanes containing a point, distance outside the drivable
//! area, nearest lane.

use criterion::{criterion_group, criterion_main, Criterion};
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::ScenarioType;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let s = generate(ScenarioType::StartingLeftTurn, 3).expect("scenario");
    let e = s.ego[s.history_frames + 30].center(1.461);
    let p = [e.x, e.y];
    c.bench_function("map_lanes_containing", |b| {
        b.iter(|| s.map.lanes_containing(black_box(p)).count())
    });
    c.bench_function("map_distance_outside_drivable", |b| {
        b.iter(|| s.map.distance_outside_drivable(black_box(p), 2.0))
    });
    c.bench_function("map_nearest_lane", |b| {
        b.iter(|| s.map.nearest_lane(black_box(p), 10.0))
    });
}

criterion_group!(map, benches);
criterion_main!(map);
