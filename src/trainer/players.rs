//! The players as the trainer holds them (docs/design.md, "The iteration"):
//! each trained approximator with its optimiser and its step, and the
//! control, which may instead be the greedy law of the value (docs/design.md,
//! "The greedy law"), with neither.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Gradients;

use crate::approximator::{Greedy, Policy};
use crate::foundation::error::{Error, Result};
use crate::iteration::optimizer::{Network, NetworkOptimizer, OptimizerConfig};

/// A trained approximator, its optimiser, and the role its steps are
/// checked and its optimiser's file named by.
pub(super) struct Player<M> {
    /// The approximator.
    pub network: M,
    optimizer: NetworkOptimizer,
    role: Network,
}

impl<M: Module> Player<M> {
    /// `network` with a fresh optimiser at the experiment's rate for `role`.
    pub fn new(network: M, config: &OptimizerConfig, role: Network) -> Self {
        let lr = match role {
            Network::Value => config.lr_value,
            Network::Policy => config.lr_policy,
            Network::Disturbance => config.lr_disturbance,
        };
        Self {
            network,
            optimizer: NetworkOptimizer::new(config, lr),
            role,
        }
    }

    /// One step of the rate times `factor` from `grads`, then the
    /// divergence check of iteration `k`.
    pub fn step(&mut self, factor: f64, grads: GradientsParams, k: usize) -> Result<()> {
        let network = self.network.clone();
        self.network = self
            .optimizer
            .checked_step(factor, network, grads, self.role, k)?;
        Ok(())
    }

    /// The optimiser's state file in a checkpoint folder.
    fn optimizer_file(&self, folder: &Path) -> PathBuf {
        folder.join(format!("{}.optim.bpk", self.role.name()))
    }

    /// Write the optimiser's state into a checkpoint folder (the network
    /// is written with the others, [`crate::approximator::Networks::save`]).
    pub fn save(&self, folder: &Path) -> Result<()> {
        let path = self.optimizer_file(folder);
        self.optimizer.save(&path).map_err(|e| Error::io(&path, e))
    }

    /// Take back `network` and the optimiser's state of a checkpoint folder.
    pub fn restore(&mut self, network: M, folder: &Path) -> Result<()> {
        let path = self.optimizer_file(folder);
        if !path.is_file() {
            return Err(Error::input(format!(
                "{}: missing from the checkpoint",
                path.display()
            )));
        }
        self.optimizer.load(&path).map_err(|e| {
            Error::input(format!("{}: corrupt optimiser state: {e}", path.display()))
        })?;
        self.network = network;
        Ok(())
    }
}

impl Player<Policy> {
    /// [`step`](Self::step) from a backward's gradients (this network's are
    /// taken out of them).
    pub fn step_from(&mut self, factor: f64, grads: &mut Gradients, k: usize) -> Result<()> {
        let params = GradientsParams::from_module(grads, &self.network);
        self.step(factor, params, k)
    }
}

/// The control player: a trained approximator, or the greedy law of the
/// value, whose policy phase is the law's evaluation against the new value.
/// One per trainer, never moved in the loop: the variants' sizes do not
/// matter.
#[allow(clippy::large_enum_variant)]
pub(super) enum Control {
    /// A trained approximator.
    Network(Player<Policy>),
    /// `u = sat(u_e - R^-1 B(x)' dV/dx / 2)`.
    Greedy(Greedy),
}

impl Control {
    /// The trained approximator, where the control is one.
    pub fn network(&self) -> Option<&Policy> {
        match self {
            Control::Network(player) => Some(&player.network),
            Control::Greedy(_) => None,
        }
    }
}
