//! The expert taking over from another driver (`generate::expert_takeover`, DAgger's
//! labels): the log before the takeover is the original one, the given history is what the
//! log holds up to the takeover frame, and from a state beside the lane the expert drives
//! back into it.

use gapsim_env::geometry::wrap_angle;
use gapsim_env::scenario::generate::{expert_takeover, generate, Contact, TakeoverLog};
use gapsim_env::scenario::{Scenario, ScenarioType};
use gapsim_env::state::EgoState;

/// Takeover frame: iteration 40 (21 history frames first).
const FRAME: usize = 21 + 40;
/// Frames checked after it (8 s).
const HORIZON: usize = 80;

fn scenario() -> Scenario {
    generate(ScenarioType::HighMagnitudeSpeed, 7).unwrap()
}

fn clean(log: TakeoverLog) -> Scenario {
    match log {
        TakeoverLog::Clean(s) => *s,
        TakeoverLog::Unclean(reason) => panic!("unclean takeover: {reason}"),
    }
}

/// Lateral offset of `p` from the pose `e` (left positive).
fn lateral(e: &EgoState, p: &EgoState) -> f64 {
    let (dx, dy) = (p.x - e.x, p.y - e.y);
    -dx * e.heading.sin() + dy * e.heading.cos()
}

#[test]
fn taking_over_on_the_log_changes_nothing_before_and_little_after() {
    let s = scenario();
    let history = &s.ego[FRAME - 20..=FRAME];
    let t = clean(expert_takeover(&s, FRAME, history, HORIZON).unwrap());
    assert_eq!(t.name, s.name);
    assert_eq!(t.ego.len(), s.ego.len());
    // before the takeover: the same world, bit for bit (ego, agents, lights)
    assert_eq!(&t.ego[..=FRAME], &s.ego[..=FRAME]);
    for (a, b) in t.agents.iter().zip(&s.agents) {
        assert_eq!(&a.states[..=FRAME], &b.states[..=FRAME], "agent {}", a.id);
    }
    assert_eq!(t.traffic_lights, s.traffic_lights);
    // after it the expert starts from its logged (noisy) state instead of its true one:
    // 4 cm of position noise, so it stays on the same course
    let worst = (FRAME + 1..FRAME + 1 + HORIZON)
        .map(|f| (t.ego[f].x - s.ego[f].x).hypot(t.ego[f].y - s.ego[f].y))
        .fold(0.0, f64::max);
    assert!(worst < 0.5, "drifted {worst} m from the original log");
    assert!(
        t.ego[FRAME + 1] != s.ego[FRAME + 1],
        "the takeover state was used"
    );
}

#[test]
fn from_beside_the_lane_the_expert_drives_back_into_it() {
    let s = scenario();
    let mut history: Vec<EgoState> = s.ego[FRAME - 20..=FRAME].to_vec();
    // the last 2 s drifted 1.2 m to the right (a car drives in the lane on the left), turned 0.05 rad away and 2 m/s slower
    let n = history.len();
    for (k, e) in history.iter_mut().enumerate() {
        let w = k as f64 / (n - 1) as f64;
        let (sin, cos) = e.heading.sin_cos();
        e.x += 1.2 * w * sin;
        e.y -= 1.2 * w * cos;
        e.heading = wrap_angle(e.heading - 0.05 * w);
        e.vx -= 2.0 * w;
    }
    let now = history[n - 1];
    let t = clean(expert_takeover(&s, FRAME, &history, HORIZON).unwrap());
    // the history is what the log holds up to the takeover frame (its times kept)
    for (k, e) in history.iter().enumerate() {
        let f = FRAME + 1 - n + k;
        assert_eq!(t.ego[f].time_us, s.ego[f].time_us);
        assert_eq!((t.ego[f].x, t.ego[f].y, t.ego[f].vx), (e.x, e.y, e.vx));
    }
    assert_eq!(&t.ego[..FRAME + 1 - n], &s.ego[..FRAME + 1 - n]);
    // the first step goes on from the drifted state: still about 1.2 m off the log
    assert!((lateral(&s.ego[FRAME + 1], &t.ego[FRAME + 1]) + 1.2).abs() < 0.3);
    assert!((t.ego[FRAME + 1].vx - now.vx).abs() < 0.5);
    // then the driver's pure pursuit brings it back to the lane: to the original log's
    // course, which keeps the lane centre within its noise (beside the log's nearest pose,
    // as the slower ego falls behind the original). Its return overshoots (0.6 m at 3 s)
    // and settles.
    let off = |k: usize| {
        let e = t.ego[FRAME + k];
        let d = |p: &EgoState| (p.x - e.x).hypot(p.y - e.y);
        let nearest = s.ego.iter().min_by(|a, b| d(a).total_cmp(&d(b))).unwrap();
        lateral(nearest, &e)
    };
    assert!(off(10) < -1.0, "1 s after: {}", off(10));
    for k in 40..HORIZON {
        assert!(off(k).abs() < 0.5, "{} m beside the lane at +{k}", off(k));
    }
    assert!(off(70).abs() < 0.2, "{}", off(70));
}

#[test]
fn an_imported_scenario_or_a_history_past_the_log_is_refused() {
    let s = scenario();
    let history = &s.ego[FRAME - 20..=FRAME];
    let mut imported = s.clone();
    imported.metadata.source = "womd".into();
    let e = expert_takeover(&imported, FRAME, history, HORIZON)
        .unwrap_err()
        .to_string();
    assert!(e.contains(&s.name) && e.contains("womd"), "{e}");
    let e = expert_takeover(&s, s.ego.len() - 10, history, HORIZON)
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not fit the log's 252 frames"), "{e}");
    let e = expert_takeover(&s, FRAME, &[], HORIZON)
        .unwrap_err()
        .to_string();
    assert!(e.contains("an empty ego history"), "{e}");
}

#[test]
fn a_takeover_inside_another_car_gives_no_label() {
    let s = scenario();
    // the ego put where a moving vehicle is at the takeover frame
    let (i, a) = s
        .agents
        .iter()
        .enumerate()
        .find(|(_, a)| a.states[FRAME].valid && a.states[FRAME].vx.hypot(a.states[FRAME].vy) > 3.0)
        .expect("a moving vehicle in the scenario");
    let st = a.states[FRAME];
    let mut now = s.ego[FRAME];
    let d = 1.461; // rear axle to centre, Pacifica
    now.x = st.x - d * st.heading.cos();
    now.y = st.y - d * st.heading.sin();
    now.heading = st.heading;
    match expert_takeover(&s, FRAME, &[now], HORIZON).unwrap() {
        TakeoverLog::Unclean(contact) => assert_eq!(
            contact,
            Contact::Agent {
                id: a.id,
                frame: FRAME + 1
            },
            "{contact}"
        ),
        TakeoverLog::Clean(_) => panic!("a takeover inside agent {i} was called clean"),
    }
}
