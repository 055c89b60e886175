//! `gapsim import-womd`, `gapsim scenario info` and `gapsim render`.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::render::{
    render_frame, render_gif, render_simulation_frame, render_simulation_gif, RenderOptions,
};
use gapsim_env::scenario::womd::import_womd;
use gapsim_env::scenario::{load_scenario, load_suite, save_scenario_json, Scenario, ScenarioType};
use gapsim_env::sim::{simulate, SimMode};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `gapsim import-womd`.
#[derive(Args)]
pub struct ImportArgs {
    /// GPUDrive / Waymo Open Motion JSON files.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Folder for the imported scenarios (NAME.json each).
    #[arg(long, default_value = "scenarios")]
    out: PathBuf,
}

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

/// Arguments of `gapsim render`.
#[derive(Args)]
pub struct RenderArgs {
    /// A scenario JSON file, or a binary suite (then pick one with --index or --type).
    scenario: PathBuf,
    /// Index of the scenario in a suite.
    #[arg(long, conflicts_with = "scenario_type")]
    index: Option<usize>,
    /// The first scenario of this type in a suite (nuPlan type name).
    #[arg(long = "type")]
    scenario_type: Option<String>,
    /// Time to draw, seconds from iteration 0 (negative: the history).
    #[arg(long, default_value_t = 0.0, conflicts_with = "gif")]
    t: f64,
    /// Write an animation of the whole log instead of one frame.
    #[arg(long)]
    gif: bool,
    /// Output file (default: NAME.png or NAME.gif beside the scenario).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Image size in pixels (square), 16 to 8192.
    #[arg(long, default_value_t = 800)]
    size: u32,
    /// Scale in pixels per metre.
    #[arg(long, default_value_t = 8.0)]
    scale: f64,
    /// Simulate the scenario first (--planner with this tracker: perfect, lqr, ilqr,
    /// rl:PATH) and draw the run: simulated ego, logged expert, plan, simulated agents.
    #[arg(long)]
    tracker: Option<String>,
    /// Planner of the simulated run: log-replay, idm, pdm-closed, plantf:PATH or
    /// torchscript:PATH.
    #[arg(long, default_value = "log-replay", requires = "tracker")]
    planner: String,
    /// Agents of the simulated run: log or idm.
    #[arg(long, default_value = "log", requires = "tracker")]
    agents: String,
    /// Vehicle model of the simulated run: kinematic or dynamic.
    #[arg(long, default_value = "kinematic", requires = "tracker")]
    vehicle_model: String,
}

/// Loads one scenario file, or a suite's scenarios.
fn load_any(path: &Path) -> Result<Vec<Scenario>> {
    let head = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if head.starts_with(b"GAPSUITE") {
        Ok(load_suite(path)?.scenarios)
    } else {
        Ok(vec![load_scenario(path)?])
    }
}

/// `gapsim import-womd`.
pub fn import(args: ImportArgs) -> Result<ExitCode> {
    let mut failed = 0;
    for f in &args.files {
        match import_womd(f) {
            Ok(s) => {
                let out = args.out.join(format!("{}.json", s.name));
                save_scenario_json(&out, &s)?;
                println!(
                    "{} -> {} ({} frames, {} agents, {} lanes)",
                    f.display(),
                    out.display(),
                    s.frames(),
                    s.agents.len(),
                    s.map.lanes.len()
                );
            }
            Err(e) => {
                eprintln!("error: {e}");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        bail!(
            "{failed} of {} files could not be imported",
            args.files.len()
        );
    }
    Ok(ExitCode::SUCCESS)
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

/// `gapsim render`.
pub fn render(args: RenderArgs) -> Result<ExitCode> {
    // Bad options fail before the scenario is loaded (or simulated) and before any image
    // is allocated.
    if !args.t.is_finite() {
        bail!("--t {}: expected a finite time in seconds", args.t);
    }
    let opts = RenderOptions {
        width: args.size,
        height: args.size,
        pixels_per_meter: args.scale,
        ..RenderOptions::default()
    };
    opts.validate()
        .with_context(|| format!("--size {} --scale {}", args.size, args.scale))?;
    let mut all = load_any(&args.scenario)?;
    let pick = match (&args.index, &args.scenario_type) {
        (Some(i), _) => *i,
        (None, Some(name)) => {
            let t = ScenarioType::from_name(name).with_context(|| {
                format!("unknown --type '{name}': expected a nuPlan scenario type name")
            })?;
            all.iter()
                .position(|s| s.scenario_type == Some(t))
                .with_context(|| format!("no {name} scenario in {}", args.scenario.display()))?
        }
        (None, None) if all.len() == 1 => 0,
        (None, None) => bail!(
            "{} holds {} scenarios: choose one with --index or --type",
            args.scenario.display(),
            all.len()
        ),
    };
    if pick >= all.len() {
        bail!(
            "--index {pick}: {} holds {} scenarios",
            args.scenario.display(),
            all.len()
        );
    }
    let s = all.swap_remove(pick);
    let ext = if args.gif { "gif" } else { "png" };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.scenario.with_extension(ext));
    if let Some(tracker) = &args.tracker {
        let tracker = crate::simulate::TrackerSpec::parse(tracker)?;
        let model = VehicleModel::from_name(&args.vehicle_model).with_context(|| {
            format!(
                "unknown --vehicle-model '{}': expected kinematic or dynamic",
                args.vehicle_model
            )
        })?;
        let mode = match args.agents.as_str() {
            "log" => SimMode::ClosedLoopNonReactive,
            "idm" => SimMode::ClosedLoopReactive,
            other => bail!("unknown --agents '{other}': expected log or idm"),
        };
        let mut planner = crate::simulate::PlannerSpec::parse(&args.planner)?.make()?;
        let mut controller = tracker.build(&model)?;
        let h = simulate(&s, planner.as_mut(), controller.as_mut(), mode)
            .with_context(|| format!("simulating {}", s.name))?;
        if args.gif {
            render_simulation_gif(&s, &h, 2, &opts, &out)?;
        } else {
            let k = (args.t * 1e6 / s.dt_us as f64).round();
            if k < 0.0 || k as usize >= h.ego.len() {
                bail!(
                    "--t {} is outside the simulated run: it covers 0 s to {:.1} s",
                    args.t,
                    s.duration_s()
                );
            }
            render_simulation_frame(&s, &h, k as usize, &opts)?.save_png(&out)?;
        }
        println!("wrote {}", out.display());
        return Ok(ExitCode::SUCCESS);
    }
    if args.gif {
        render_gif(&s, 0..s.frames(), 2, &opts, &out)?;
    } else {
        let frame = s.history_frames as f64 + (args.t * 1e6 / s.dt_us as f64).round();
        if frame < 0.0 || frame >= s.frames() as f64 {
            bail!(
                "--t {} is outside the scenario: it covers {:.1} s to {:.1} s",
                args.t,
                -(s.history_frames as f64) * s.dt_us as f64 * 1e-6,
                (s.frames() - 1 - s.history_frames) as f64 * s.dt_us as f64 * 1e-6
            );
        }
        render_frame(&s, frame as usize, &opts)?.save_png(&out)?;
    }
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}
