//! Generates a few scenarios of every type and reports attempts and time (a development aid:
//! `cargo run --release -p gapsim-env --example gen_probe [SEEDS]`).
use gapsim_env::scenario::generate::generate;
use gapsim_env::scenario::ScenarioType;
fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    for t in ScenarioType::ALL {
        let start = std::time::Instant::now();
        let mut attempts = Vec::new();
        let mut errors = Vec::new();
        for seed in 0..n {
            match generate(t, seed) {
                Ok(s) => attempts.push(
                    s.metadata
                        .origin
                        .unwrap_or_default()
                        .replace("attempt ", ""),
                ),
                Err(e) => errors.push(e.to_string()),
            }
        }
        println!(
            "{:<55} {:>6.3}s/scenario attempts {:?} errors {}",
            t.name(),
            start.elapsed().as_secs_f64() / n as f64,
            attempts,
            errors.len()
        );
        for e in errors.iter().take(1) {
            println!("    {e}");
        }
    }
}
