//! What the commands that run a suite share on their command lines: the planner and
//! tracker specs (`--planner`, `--tracker`) and libtorch's thread count.

use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_adapter::AdapterCheckpoint;
use gapsim_env::dynamics::{ActuatorConfig, VehicleModel};
use gapsim_env::planner::{BatchPlanner, IdmPlanner, LogReplay, PdmClosed, Planner};
use gapsim_env::rl::EnvPlanner;
use gapsim_env::scenario::Scenario;
use gapsim_env::tracker::{Controller, ControllerKind, TwoStageController};
use gapsim_planner::checkpoint::WeightsFile;
use gapsim_planner::neural::{NeuralPlanner, MAX_REPLAN_INTERVAL};
use gapsim_planner::plantf::{plantf_planner, PlanTfPlanner, MAX_BATCH};
use gapsim_planner::torchscript::TorchScriptNetwork;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The planners selectable by name.
#[derive(Debug, Clone)]
pub enum PlannerSpec {
    /// nuPlan's log-replay planner.
    LogReplay,
    /// The IDM planner.
    Idm,
    /// PDM-Closed.
    PdmClosed,
    /// PlanTF from a weights file (`plantf:PATH`: a `gapsim train-planner` checkpoint or a
    /// converted release), replanning every `replan_interval` iterations.
    PlanTf {
        /// The weights.
        file: Arc<WeightsFile>,
        /// planTF's replan interval (1: every iteration).
        replan_interval: usize,
    },
    /// A TorchScript planner exported from Python (`torchscript:PATH`), replanning every
    /// `replan_interval` iterations.
    TorchScript {
        /// The exported module.
        path: PathBuf,
        /// planTF's replan interval (1: every iteration).
        replan_interval: usize,
    },
}

impl PlannerSpec {
    /// The names `parse` accepts, for messages.
    pub const NAMES: &'static str = "log-replay, idm, pdm-closed, plantf:PATH or torchscript:PATH";

    /// The planner of that name (a network's file is read and the network built once here,
    /// so that a bad file fails before any simulation); networks replan every iteration.
    pub fn parse(name: &str) -> Result<Self> {
        if let Some(path) = name.strip_prefix("plantf:") {
            // a `train-planner --out` folder stands for its checkpoint
            let dir = Path::new(path);
            let checkpoint = dir.join("checkpoint.safetensors");
            let path = if dir.is_dir() && checkpoint.is_file() {
                checkpoint
            } else {
                dir.to_path_buf()
            };
            let file = WeightsFile::read(&path).with_context(|| format!("--planner {name}"))?;
            plantf_planner(&file).with_context(|| format!("--planner {name}"))?;
            return Ok(Self::PlanTf {
                file: Arc::new(file),
                replan_interval: 1,
            });
        }
        if let Some(path) = name.strip_prefix("torchscript:") {
            TorchScriptNetwork::load(path).with_context(|| format!("--planner {name}"))?;
            return Ok(Self::TorchScript {
                path: PathBuf::from(path),
                replan_interval: 1,
            });
        }
        Ok(match name {
            "log-replay" => Self::LogReplay,
            "idm" => Self::Idm,
            "pdm-closed" => Self::PdmClosed,
            other => bail!("unknown --planner '{other}': expected {}", Self::NAMES),
        })
    }

    /// [`PlannerSpec::parse`] with planTF's replan interval (`--replan-interval`): a network
    /// plans every `interval` iterations and follows its last plan in between; the
    /// rule-based planners plan every iteration, and any other interval is an error for them.
    pub fn parse_with_replan(name: &str, interval: usize) -> Result<Self> {
        let spec = Self::parse(name)?;
        spec.with_replan_interval(interval)
            .with_context(|| format!("--planner {name} --replan-interval {interval}"))
    }

    /// This planner with `interval` as its replan interval (see
    /// [`PlannerSpec::parse_with_replan`]); a network checks the interval here.
    pub fn with_replan_interval(self, interval: usize) -> Result<Self> {
        let check = || -> Result<()> {
            if !(1..=MAX_REPLAN_INTERVAL).contains(&interval) {
                bail!("--replan-interval {interval}: expected 1 to {MAX_REPLAN_INTERVAL}");
            }
            Ok(())
        };
        Ok(match self {
            Self::PlanTf { file, .. } => {
                check()?;
                Self::PlanTf {
                    file,
                    replan_interval: interval,
                }
            }
            Self::TorchScript { path, .. } => {
                check()?;
                Self::TorchScript {
                    path,
                    replan_interval: interval,
                }
            }
            rule_based if interval == 1 => rule_based,
            _ => bail!(
                "--replan-interval {interval}: only network planners (plantf:, torchscript:) \
                 replan at an interval; the rule-based planners plan every iteration"
            ),
        })
    }

    /// The replan interval (1 for the rule-based planners).
    pub fn replan_interval(&self) -> usize {
        match self {
            Self::PlanTf {
                replan_interval, ..
            }
            | Self::TorchScript {
                replan_interval, ..
            } => *replan_interval,
            _ => 1,
        }
    }

    /// A planner for one scenario (IDM and PDM-Closed keep per-scenario state; a network
    /// is built from its file).
    pub fn make(&self) -> Result<Box<dyn Planner>> {
        Ok(match self {
            Self::LogReplay => Box::new(LogReplay),
            Self::Idm => Box::new(IdmPlanner::default()),
            Self::PdmClosed => Box::new(PdmClosed::default()),
            Self::PlanTf { file, .. } => Box::new(self.plantf(file)?),
            Self::TorchScript { path, .. } => Box::new(self.torchscript(path)?),
        })
    }

    /// For a network: one planner for a whole batch of scenarios (one forward pass per
    /// iteration); `None` for the rule-based planners.
    pub fn batch_planner(&self) -> Result<Option<Box<dyn BatchPlanner>>> {
        Ok(match self {
            Self::PlanTf { file, .. } => Some(Box::new(self.plantf(file)?)),
            Self::TorchScript { path, .. } => Some(Box::new(self.torchscript(path)?)),
            _ => None,
        })
    }

    fn plantf(&self, file: &WeightsFile) -> Result<PlanTfPlanner> {
        Ok(plantf_planner(file)?.with_replan_interval(self.replan_interval())?)
    }

    fn torchscript(&self, path: &Path) -> Result<NeuralPlanner<TorchScriptNetwork>> {
        Ok(
            NeuralPlanner::new(TorchScriptNetwork::load(path)?, MAX_BATCH)
                .with_replan_interval(self.replan_interval())?,
        )
    }

    /// The planner as the RL environment's frozen planner (networks plan the batch of envs).
    pub fn env_planner(self) -> Result<EnvPlanner> {
        if let Some(batched) = self.batch_planner()? {
            return Ok(EnvPlanner::Batched(batched));
        }
        Ok(EnvPlanner::PerEpisode(Arc::new(move |_: &Scenario| {
            self.make()
                .expect("rule-based planners are built without failing")
        })))
    }
}

/// The trackers selectable by name: nuPlan's controllers or a trained RL adapter.
#[derive(Debug, Clone)]
pub enum TrackerSpec {
    /// Perfect tracking, LQR, iLQR or iLQR's acceleration with LQR's steering.
    Classic(ControllerKind),
    /// An RL adapter checkpoint (`rl:PATH`).
    Rl(Arc<AdapterCheckpoint>),
}

impl TrackerSpec {
    /// `perfect`, `lqr`, `ilqr`, `ilqr-lqr` or `rl:PATH` (the checkpoint is read and checked
    /// here).
    pub fn parse(name: &str) -> Result<Self> {
        if let Some(path) = name.strip_prefix("rl:") {
            let checkpoint =
                AdapterCheckpoint::load(path).with_context(|| format!("--tracker {name}"))?;
            return Ok(Self::Rl(Arc::new(checkpoint)));
        }
        ControllerKind::from_name(name)
            .map(Self::Classic)
            .with_context(|| {
                format!(
                    "unknown --tracker '{name}': expected {} or rl:PATH",
                    ControllerKind::NAMES.join(", ")
                )
            })
    }

    /// The name as reports print it (`rl` for an adapter).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Classic(k) => k.name(),
            Self::Rl(_) => "rl-adapter",
        }
    }

    /// A controller driving `model`.
    pub fn build(&self, model: &VehicleModel) -> Result<Box<dyn Controller>> {
        Ok(match self {
            Self::Classic(k) => k.build(model.clone(), ActuatorConfig::default())?,
            Self::Rl(c) => Box::new(TwoStageController::new(c.tracker()?, model.clone())),
        })
    }
}

/// libtorch's thread count, for the commands that run networks over a suite.
#[derive(Args, Debug, Clone, Copy)]
pub struct TorchThreads {
    /// libtorch threads per network (default: 1 when RL adapters track the scenarios, one
    /// network on each rayon thread; otherwise libtorch's choice, one per core)
    #[arg(long)]
    torch_threads: Option<i32>,
}

impl TorchThreads {
    /// Sets libtorch's thread count for a run whose trackers are `trackers`.
    pub fn apply<'a>(self, trackers: impl IntoIterator<Item = &'a TrackerSpec>) -> Result<()> {
        let threads = match self.torch_threads {
            Some(t) if t < 1 => bail!("--torch-threads {t}: expected at least 1"),
            Some(t) => t,
            None if trackers
                .into_iter()
                .any(|t| matches!(t, TrackerSpec::Rl(_))) =>
            {
                1
            }
            None => return Ok(()),
        };
        tch::set_num_threads(threads);
        Ok(())
    }
}
