//! The scenario generator: every type's criteria hold on its generated log, the expert is
//! clean, route lane graphs are connected, and generation is deterministic.

use gapsim::env::scenario::generate::{ego_box, generate, generate_suite, rejection, tag};
use gapsim::env::scenario::ScenarioType;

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

#[test]
fn routes_are_connected_lane_chains() {
    for (i, t) in ScenarioType::ALL.into_iter().enumerate() {
        let s = generate(t, 2000 + i as u64).unwrap();
        assert!(!s.route.is_empty(), "{}", t.name());
        // consecutive route roadblocks are linked in the roadblock graph (lane changes stay
        // within one roadblock)
        for w in s.route.windows(2) {
            let rb = &s.map.roadblocks[w[0] as usize];
            let linked = rb.successors.contains(&w[1])
                || s.map.roadblocks[w[1] as usize].successors.contains(&w[0]);
            assert!(
                linked,
                "{}: route {:?} breaks between {} and {}",
                t.name(),
                s.route,
                w[0],
                w[1]
            );
        }
        // every lane's boundaries stay half a width from its baseline: they never cross it
        for (li, l) in s.map.lanes.iter().enumerate() {
            for p in l.left.points().iter().chain(l.right.points()) {
                let d = l.baseline.project(*p).distance;
                assert!(
                    d > 0.25 * l.width,
                    "{}: lane {li} boundary within {d} m of its baseline",
                    t.name()
                );
            }
        }
        // the expert never touches an agent
        for (f, e) in s.ego.iter().enumerate() {
            let eb = ego_box(e);
            for a in &s.agents {
                let st = a.states[f];
                if st.valid {
                    let ab = gapsim::env::geometry::OrientedBox::new(
                        gapsim::env::geometry::Pose::new(st.x, st.y, st.heading),
                        a.length,
                        a.width,
                    );
                    assert!(!eb.intersects(&ab), "{}: contact at frame {f}", t.name());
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
