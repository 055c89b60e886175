//! `gapsim render`: a scenario (or a simulation of it) as a PNG frame or a GIF.

use crate::scenario::load_any;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::dynamics::VehicleModel;
use gapsim_env::render::{
    render_frame, render_gif, render_simulation_frame, render_simulation_gif, RenderOptions,
};
use gapsim_env::scenario::ScenarioType;
use gapsim_env::sim::{simulate, SimMode};
use std::path::PathBuf;
use std::process::ExitCode;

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
        let tracker = crate::specs::TrackerSpec::parse(tracker)?;
        let model = VehicleModel::from_name(&args.vehicle_model).with_context(|| {
            format!(
                "unknown --vehicle-model '{}': expected kinematic or dynamic",
                args.vehicle_model
            )
        })?;
        let mode = SimMode::from_names("closed", &args.agents)
            .with_context(|| format!("--agents {}", args.agents))?;
        let mut planner = crate::specs::PlannerSpec::parse(&args.planner)?.make()?;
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
