//! The scenario generator: every type's criteria hold on its generated log, the expert is
//! clean, route lane graphs are connected, and generation is deterministic.

use gapsim::env::geometry::{OrientedBox, Pose};
use gapsim::env::scenario::generate::{ego_box, generate, generate_suite, rejection, tag};
use gapsim::env::scenario::ScenarioType;
use proptest::prelude::*;

#[test]
fn every_type_generates_and_meets_its_criteria() {
    for (i, t) in ScenarioType::ALL.into_iter().enumerate() {
        let s = generate(t, 1000 + i as u64).unwrap_or_else(|e| panic!("{}: {e}", t.name()));
        assert_eq!(s.scenario_type, Some(t));
        assert!(tag::matches(&s, t), "{}: criteria not met", t.name());
        assert_eq!(rejection(&s, t), None);
        assert_eq!(s.frames(), 21 + 150 + 1 + 80);
        s.validate().unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(28))]

    /// Over random (type, seed): routes are connected roadblock chains, lane boundaries keep
    /// their distance from the baselines, the expert never touches an agent and keeps every
    /// corner within 0.3 m of the drivable area.
    #[test]
    fn generated_scenarios_are_consistent_and_clean(ti in 0usize..14, seed in 0u64..1_000_000) {
        let t = ScenarioType::ALL[ti];
        let s = generate(t, seed).unwrap();
        prop_assert!(!s.route.is_empty());
        for w in s.route.windows(2) {
            let linked = s.map.roadblocks[w[0] as usize].successors.contains(&w[1])
                || s.map.roadblocks[w[1] as usize].successors.contains(&w[0]);
            prop_assert!(linked, "{}: route {:?} breaks between {} and {}", t.name(), s.route, w[0], w[1]);
        }
        for (li, l) in s.map.lanes.iter().enumerate() {
            for p in l.left.points().iter().chain(l.right.points()) {
                let d = l.baseline.project(*p).distance;
                prop_assert!(d > 0.25 * l.width, "{}: lane {li} boundary within {d} m of its baseline", t.name());
            }
        }
        for (f, e) in s.ego.iter().enumerate() {
            let eb = ego_box(e);
            for c in eb.corners() {
                let out = s.map.distance_outside_drivable(c, 2.0);
                prop_assert!(out < 0.3, "{}: ego corner {out} m off the drivable area at frame {f}", t.name());
            }
            for a in &s.agents {
                let st = a.states[f];
                if st.valid {
                    let ab = OrientedBox::new(Pose::new(st.x, st.y, st.heading), a.length, a.width);
                    prop_assert!(!eb.intersects(&ab), "{}: contact with {} at frame {f}", t.name(), a.id);
                }
            }
        }
    }
}

#[test]
fn suites_regenerate_identically_whatever_the_thread_count() {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one
        .install(|| generate_suite("synth-test14-random", 7, 1, &|_, _| {}))
        .unwrap();
    let b = generate_suite("synth-test14-random", 7, 1, &|_, _| {}).unwrap();
    assert!(
        a == b,
        "suite differs between 1 thread and the default pool"
    );
    let c = generate_suite("synth-test14-random", 8, 1, &|_, _| {}).unwrap();
    assert!(a != c, "a different seed gave the same suite");
}
