use gapsim_env::scenario::generate::{generate_unchecked, rejection};
use gapsim_env::scenario::ScenarioType;
fn main() {
    let t = ScenarioType::from_name(&std::env::args().nth(1).unwrap()).unwrap();
    for seed in 0..8 {
        let s = generate_unchecked(t, seed).unwrap();
        let r = rejection(&s, t);
        let ped = s
            .agents
            .iter()
            .find(|a| a.kind == gapsim_env::scenario::AgentKind::Pedestrian);
        let mut line = String::new();
        for f in (21..100).step_by(6) {
            let e = s.ego[f];
            let c = e.center(1.461);
            let p = ped.map(|p| p.states[f]).unwrap_or_default();
            line += &format!(" f{f}:v{:.1},d{:.1}", e.vx, (p.x - c.x).hypot(p.y - c.y));
        }
        println!("seed {seed}: {:?}\n  {line}", r);
    }
}
