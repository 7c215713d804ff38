//! One optimiser per network (burn's), with its base learning rate; the
//! schedule scales every rate by the same factor at each iteration.

use burn::module::Module;
use std::path::Path;

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord, SgdConfig};
use burn::store::RecordError;

use super::finite;
use crate::error::Result;
use crate::experiment::{Network, OptimizerConfig, OptimizerKind, Schedule};

/// The optimiser of one network.
pub struct NetworkOptimizer {
    optim: ModuleOptimizer,
    lr: f64,
}

impl NetworkOptimizer {
    /// The experiment's optimiser with base learning rate `lr`.
    pub fn new(config: &OptimizerConfig, lr: f64) -> Self {
        let optim = match config.kind {
            // Plain gradient descent: SGD without momentum or weight decay.
            OptimizerKind::Gd => SgdConfig::new().init(),
            OptimizerKind::Adam => AdamConfig::new()
                .with_beta_1(config.betas[0] as f32)
                .with_beta_2(config.betas[1] as f32)
                .with_epsilon(config.epsilon as f32)
                .init(),
        };
        Self { optim, lr }
    }

    /// Save the optimiser's state (Adam's moments and step counts) as a burn record.
    pub fn save(&self, path: &Path) -> std::result::Result<(), RecordError> {
        self.optim.to_record().save(path)
    }

    /// Load a state saved by [`save`](Self::save).
    pub fn load(&mut self, path: &Path) -> std::result::Result<(), RecordError> {
        let record = OptimizerRecord::load(path)?;
        self.optim = self.optim.clone().load_record(record);
        Ok(())
    }

    /// One descent step on `module` with learning rate `lr * factor`.
    pub fn step<M: Module>(&mut self, factor: f64, module: M, grads: GradientsParams) -> M {
        self.optim.step(self.lr * factor, module, grads)
    }

    /// [`step`](Self::step) on the `which` network of iteration `iteration`,
    /// then its divergence check.
    pub fn checked_step<M: Module>(
        &mut self,
        factor: f64,
        module: M,
        grads: GradientsParams,
        which: Network,
        iteration: usize,
    ) -> Result<M> {
        let module = self.step(factor, module, grads);
        let (phase, name) = match which {
            Network::Value => ("value phase", "value"),
            Network::Policy => ("policy phase", "policy"),
            Network::Disturbance => ("policy phase", "disturbance"),
        };
        finite::parameters(&module, iteration, phase, name).map(|()| module)
    }
}

/// The schedule's factor for `network` at (0-based) iteration `k`: 1 without a schedule.
pub fn lr_factor(schedule: Option<&Schedule>, network: Network, k: usize) -> f64 {
    schedule.map_or(1.0, |s| s.factor(network, k))
}
