//! The optimisers: one per network (burn's), with its base learning rate,
//! its settings (`[optimizer]`), the learning-rate schedule that scales the
//! rates at each iteration, and iterate averaging.

use burn::module::Module;
use std::path::Path;

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord, SgdConfig};
use burn::store::RecordError;

mod average;
pub mod finite;
mod schedule;

pub use average::{AVERAGE_SUFFIX, Average, AverageState, Averages};
pub use schedule::{Schedule, lr_factor};

use serde::{Deserialize, Serialize};

use crate::foundation::error::Result;
use crate::foundation::validate::{Check, invalid, positive};

/// Optimiser settings, one learning rate per network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Optimiser kind.
    pub kind: OptimizerKind,
    /// Adam's `beta_1`, `beta_2`.
    #[serde(default = "default_betas")]
    pub betas: [f64; 2],
    /// Adam's epsilon.
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    /// Learning rate of the value network.
    pub lr_value: f64,
    /// Iterations at the start in which the value is held (not stepped):
    /// the policy first learns against the value prior, so the value is
    /// fitted to a policy that holds the operating point (docs/results.md).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub value_warmup: usize,
    /// Learning rate of the policy network.
    pub lr_policy: f64,
    /// Learning rate of the disturbance network.
    pub lr_disturbance: f64,
    /// Optional learning-rate schedule (constant when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schedule: Option<Schedule>,
    /// Optional iterate averaging: an averaged copy of every network, kept
    /// beside the trained one and never fed back into training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<Average>,
}

fn is_zero(k: &usize) -> bool {
    *k == 0
}

fn default_betas() -> [f64; 2] {
    [0.9, 0.999]
}

fn default_epsilon() -> f64 {
    1e-8
}

/// Optimiser kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Plain gradient descent (burn's SGD without momentum).
    Gd,
    /// Adam (burn's), with `betas` and `epsilon`.
    Adam,
}

/// The three approximators, by role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Network {
    /// `V(x; omega)`.
    Value,
    /// `u(x; theta)`.
    Policy,
    /// `w(x; eta)`.
    Disturbance,
}

impl Network {
    /// The role's name, as files, tensors and messages write it.
    pub fn name(self) -> &'static str {
        match self {
            Network::Value => "value",
            Network::Policy => "policy",
            Network::Disturbance => "disturbance",
        }
    }
}

pub(crate) fn all_networks() -> Vec<Network> {
    vec![Network::Value, Network::Policy, Network::Disturbance]
}

impl OptimizerConfig {
    /// Check the settings.
    pub fn validate(&self) -> Check {
        let o = self;
        let [beta_1, beta_2] = o.betas;
        if !(0.0..1.0).contains(&beta_1) || !(0.0..1.0).contains(&beta_2) {
            return invalid(
                "optimizer.betas",
                format!("expected two numbers in [0, 1), got [{beta_1}, {beta_2}]"),
            );
        }
        positive("optimizer.epsilon", o.epsilon)?;
        for (field, lr) in [
            ("optimizer.lr_value", o.lr_value),
            ("optimizer.lr_policy", o.lr_policy),
            ("optimizer.lr_disturbance", o.lr_disturbance),
        ] {
            positive(field, lr)?;
        }
        match o.schedule {
            Some(Schedule::Exponential { decay, .. }) if !(decay > 0.0 && decay <= 1.0) => {
                return invalid(
                    "optimizer.schedule.decay",
                    format!("expected a factor in (0, 1], got {decay}"),
                );
            }
            Some(Schedule::Step { every: 0, .. }) => {
                return invalid("optimizer.schedule.every", "expected at least 1 iteration");
            }
            Some(Schedule::Step { factor, .. }) if !(factor > 0.0 && factor <= 1.0) => {
                return invalid(
                    "optimizer.schedule.factor",
                    format!("expected a factor in (0, 1], got {factor}"),
                );
            }
            _ => {}
        }
        match o.average {
            Some(Average::Tail { last: 0 }) => {
                return invalid("optimizer.average.last", "expected at least 1 iteration");
            }
            Some(Average::Ema { decay }) if !(decay > 0.0 && decay < 1.0) => {
                return invalid(
                    "optimizer.average.decay",
                    format!("expected a weight in (0, 1), got {decay}"),
                );
            }
            _ => {}
        }
        Ok(())
    }
}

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
        let phase = match which {
            Network::Value => "value phase",
            Network::Policy | Network::Disturbance => "policy phase",
        };
        finite::parameters(&module, iteration, phase, which.name()).map(|()| module)
    }
}
