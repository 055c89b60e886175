//! `gapsim track`: one nuPlan tracker conformance case through a controller.

use anyhow::{Context, Result};
use clap::Args;
use gapsim_env::conformance::{TrackingCase, TrackingResult};
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::tracker::ControllerKind;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `gapsim track`.
#[derive(Args)]
pub struct TrackArgs {
    /// The case file (format gapsim-tracker-case/1).
    case: PathBuf,
    /// Controller: lqr, ilqr or perfect.
    #[arg(long)]
    controller: String,
    /// Vehicle model: kinematic (nuPlan's bicycle, default) or dynamic.
    #[arg(long, default_value = "kinematic")]
    vehicle_model: String,
    /// Actuator transport delay in steps (0: none; at most 50, 5 s).
    #[arg(long, default_value_t = 0)]
    actuator_delay: usize,
    /// Saturate the commanded acceleration at this value [m/s^2].
    #[arg(long)]
    max_accel: Option<f64>,
    /// Saturate the commanded deceleration at minus this value [m/s^2].
    #[arg(long)]
    max_decel: Option<f64>,
    /// Saturate the commanded |steering rate| at this value [rad/s].
    #[arg(long)]
    max_steering_rate: Option<f64>,
    /// Write the result here (gapsim-tracker-result/1) instead of standard output.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn controller_kind(name: &str) -> Result<ControllerKind> {
    ControllerKind::from_name(name).with_context(|| {
        format!(
            "unknown --controller '{name}': expected one of {}",
            ControllerKind::NAMES.join(", ")
        )
    })
}

fn vehicle_model(name: &str) -> Result<VehicleModel> {
    VehicleModel::from_name(name).with_context(|| {
        format!(
            "unknown --vehicle-model '{name}': expected one of {}",
            VehicleModel::NAMES.join(", ")
        )
    })
}

/// `gapsim track`.
pub fn track(args: TrackArgs) -> Result<ExitCode> {
    let kind = controller_kind(&args.controller)?;
    let model = vehicle_model(&args.vehicle_model)?;
    let actuator = ActuatorConfig {
        delay_steps: args.actuator_delay,
        min_accel: args.max_decel.map(|d| -d),
        max_accel: args.max_accel,
        max_steering_rate: args.max_steering_rate,
    };
    actuator.validate().context(
        "bad actuator option (--actuator-delay, --max-accel, --max-decel or --max-steering-rate)",
    )?;
    let case = TrackingCase::load(&args.case)?;
    let states = case.run(&args.case, kind, model, actuator)?;
    let result = TrackingResult::from_states(&case.name, kind.name(), &states);
    let json = serde_json::to_string_pretty(&result)?;
    match args.out {
        Some(path) => gapsim_env::atomic_file::write(&path, json.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => println!("{json}"),
    }
    Ok(ExitCode::SUCCESS)
}
