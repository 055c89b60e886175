//! `gapsim scenario info` and `gapsim scenario stats`: what a scenario or a suite holds.

use anyhow::{Context, Result};
use clap::Subcommand;
use gapsim_env::scenario::{load_scenario, load_suite, Scenario};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `gapsim scenario ...`.
#[derive(Subcommand)]
pub enum ScenarioCommand {
    /// Type, length, agent counts and map size of a scenario (or of each scenario of a suite).
    Info {
        /// A scenario JSON file or a binary suite.
        file: PathBuf,
    },
    /// Distributions of the expert's motion over the simulated part of every scenario,
    /// beside nuPlan's comfort bounds, and the memory the loaded scenarios take.
    Stats {
        /// A scenario JSON file or a binary suite.
        file: PathBuf,
        /// Write the table as markdown here too.
        #[arg(long)]
        markdown: Option<PathBuf>,
    },
}

/// Loads one scenario file, or a suite's scenarios.
pub(crate) fn load_any(path: &Path) -> Result<Vec<Scenario>> {
    let head = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if head.starts_with(b"GAPSUITE") {
        Ok(load_suite(path)?.scenarios)
    } else {
        Ok(vec![load_scenario(path)?])
    }
}

/// `gapsim scenario info`.
pub fn scenario(cmd: ScenarioCommand) -> Result<ExitCode> {
    match cmd {
        ScenarioCommand::Info { file } => info(&file),
        ScenarioCommand::Stats { file, markdown } => stats(&file, markdown.as_deref()),
    }
}

/// Resident memory of this process [bytes] (Linux), if readable.
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn stats(file: &Path, markdown: Option<&Path>) -> Result<ExitCode> {
    let before = resident_bytes();
    let all = load_any(file)?;
    let after = resident_bytes();
    // (name, values, comfort bound description, inside-bound predicate)
    type Bound = fn(f64) -> bool;
    let mut series: Vec<(&str, Vec<f64>, &str, Bound)> = vec![
        ("speed [m/s]", vec![], "-", |_| true),
        (
            "longitudinal acceleration [m/s^2]",
            vec![],
            "(-4.05, 2.40)",
            |a| a > -4.05 && a < 2.40,
        ),
        (
            "longitudinal jerk [m/s^3]",
            vec![],
            "abs(jerk) < 4.13",
            |j| j.abs() < 4.13,
        ),
        ("lateral acceleration [m/s^2]", vec![], "abs < 4.89", |a| {
            a.abs() < 4.89
        }),
        ("yaw rate [rad/s]", vec![], "abs < 0.95", |w| w.abs() < 0.95),
        ("yaw acceleration [rad/s^2]", vec![], "abs < 1.93", |w| {
            w.abs() < 1.93
        }),
    ];
    for s in &all {
        let dt = s.dt_us as f64 * 1e-6;
        let frames = s.history_frames..=(s.history_frames + s.iterations).min(s.frames() - 1);
        for f in frames {
            let e = &s.ego[f];
            series[0].1.push(e.vx);
            series[1].1.push(e.ax);
            if f > 0 {
                series[2].1.push((e.ax - s.ego[f - 1].ax) / dt);
                series[5].1.push((e.yaw_rate - s.ego[f - 1].yaw_rate) / dt);
            }
            series[3].1.push(e.vx * e.yaw_rate);
            series[4].1.push(e.yaw_rate);
        }
    }
    let mut lines = vec![
        format!(
            "Expert ego over the simulated part of {} scenarios ({}), from `gapsim scenario stats {}`:",
            all.len(),
            all.first().map_or("", |s| s.metadata.source.as_str()),
            file.display()
        ),
        String::new(),
        "| signal | p1 | p5 | median | p95 | p99 | nuPlan comfort bound | frames inside |".into(),
        "|---|---|---|---|---|---|---|---|".into(),
    ];
    for (name, v, bound, inside) in &mut series {
        v.sort_by(f64::total_cmp);
        let frac = v.iter().filter(|&&x| inside(x)).count() as f64 / v.len().max(1) as f64;
        lines.push(format!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {bound} | {:.1} % |",
            percentile(v, 0.01),
            percentile(v, 0.05),
            percentile(v, 0.5),
            percentile(v, 0.95),
            percentile(v, 0.99),
            100.0 * frac
        ));
    }
    if let (Some(a), Some(b)) = (before, after) {
        let per = b.saturating_sub(a) as f64 / all.len().max(1) as f64;
        lines.push(String::new());
        lines.push(format!(
            "Memory: {:.1} MB resident for {} loaded scenarios, {:.0} KB per scenario.",
            b.saturating_sub(a) as f64 / 1e6,
            all.len(),
            per / 1e3
        ));
    }
    let text = lines.join("\n");
    println!("{text}");
    if let Some(md) = markdown {
        std::fs::write(md, format!("{text}\n"))
            .with_context(|| format!("cannot write {}", md.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn info(file: &Path) -> Result<ExitCode> {
    for s in load_any(file)? {
        let [veh, ped, bic, obj] = s.agent_counts();
        let b = s.map.bounds();
        println!("{}", s.name);
        println!(
            "  type            {}",
            s.scenario_type.map_or("untagged", |t| t.name())
        );
        println!(
            "  length          {:.1} s simulated ({} iterations), {} frames at {} Hz, {} history frames",
            s.duration_s(),
            s.iterations,
            s.frames(),
            1e6 / s.dt_us as f64,
            s.history_frames
        );
        println!("  agents          {veh} vehicles, {ped} pedestrians, {bic} bicycles, {obj} static objects");
        let connectors = s
            .map
            .lanes
            .iter()
            .filter(|l| l.kind == gapsim_env::map::LaneKind::Connector)
            .count();
        println!(
            "  map             {} lanes + {connectors} connectors, {} roadblocks, {} crosswalks, {} traffic lights, {:.0} x {:.0} m",
            s.map.lanes.len() - connectors,
            s.map.roadblocks.len(),
            s.map.crosswalks.len(),
            s.map.traffic_lights.len(),
            b[2] - b[0],
            b[3] - b[1]
        );
        println!("  route           {} roadblocks", s.route.len());
        println!(
            "  source          {} {}{}",
            s.metadata.source,
            s.metadata.version,
            s.metadata
                .seed
                .map(|x| format!(", seed {x}"))
                .unwrap_or_default()
        );
    }
    Ok(ExitCode::SUCCESS)
}
