//! The PlanTF network as a frozen planner: a weights file (a gapsim checkpoint or a
//! converted release) loaded in eval mode; the argmax mode's 80 poses become the plan.

use tch::{nn::VarStore, Device, Tensor};

use crate::batch::Batch;
use crate::checkpoint::WeightsFile;
use crate::error::PlannerError;
use crate::features::FeatureConfig;
use crate::model::PlanTf;
use crate::neural::{NeuralPlanner, PlanNetwork};

/// The PlanTF network with its weights, on the CPU, in eval mode.
pub struct PlanTfNetwork {
    _vs: VarStore,
    model: PlanTf,
    features: FeatureConfig,
}

impl std::fmt::Debug for PlanTfNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlanTfNetwork").finish_non_exhaustive()
    }
}

impl PlanTfNetwork {
    /// Builds the network `file`'s header describes and loads its weights.
    pub fn from_file(file: &WeightsFile) -> Result<Self, PlannerError> {
        let vs = VarStore::new(Device::Cpu);
        let model = PlanTf::new(vs.root(), &file.header().model)?;
        file.load_into(&vs)?;
        Ok(Self {
            _vs: vs,
            model,
            features: file.header().features.clone(),
        })
    }

    /// A freshly initialised network (from torch's generator; for benchmarks and tests).
    pub fn new(
        model: &crate::config::PlanTfConfig,
        features: FeatureConfig,
    ) -> Result<Self, PlannerError> {
        let vs = VarStore::new(Device::Cpu);
        let model = PlanTf::new(vs.root(), model)?;
        Ok(Self {
            _vs: vs,
            model,
            features,
        })
    }

    /// The network.
    pub fn model(&self) -> &PlanTf {
        &self.model
    }
}

impl PlanNetwork for PlanTfNetwork {
    fn name(&self) -> &str {
        "plantf"
    }

    fn feature_config(&self) -> &FeatureConfig {
        &self.features
    }

    fn plan_poses(&self, batch: &Batch) -> Result<Tensor, PlannerError> {
        Ok(self.model.f_forward_t(batch, false)?.output_trajectory)
    }
}

/// PlanTF as a simulator planner.
pub type PlanTfPlanner = NeuralPlanner<PlanTfNetwork>;

/// Most scenes per forward pass of the planner (bounds the attention's memory).
pub const MAX_BATCH: usize = 64;

/// A planner serving the network of `file`.
pub fn plantf_planner(file: &WeightsFile) -> Result<PlanTfPlanner, PlannerError> {
    Ok(NeuralPlanner::new(
        PlanTfNetwork::from_file(file)?,
        MAX_BATCH,
    ))
}
