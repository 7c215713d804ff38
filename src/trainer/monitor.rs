//! What the loop holds against the cost the closed loop pays (docs/design.md
//! "What a run shows: diagnostics and the value check" and "The best iterate
//! and the start"): the value check's starts and worst disturbance, the
//! check of the fresh networks, the best iterate it picks, and the value
//! targets' refresh, which rolls out from the same starts.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Tensor;

use super::Trainer;
use super::checkpoint::BestState;
use super::networks::BEST_SUFFIX;
use crate::approximator::Networks;
use crate::foundation::error::Result;
use crate::iteration::closed_loop::LinearFeedback;
use crate::iteration::value_check::{self, ValueCheck};
use crate::iteration::value_targets::TargetPair;

/// The value check's part of the trainer.
pub(super) struct Monitor {
    /// The check's starts `[B, n]`.
    pub starts: Tensor<2>,
    /// The linearisation's worst disturbance, for the check's worst-case
    /// estimate.
    worst: Option<LinearFeedback>,
    /// The check of the fresh networks, where checks run: what the run
    /// must beat.
    pub start: Option<ValueCheck>,
    /// The best iterate by the check so far.
    best: Option<(Networks, BestState)>,
}

impl Monitor {
    /// A monitor with no check run yet.
    pub fn new(starts: Tensor<2>, worst: Option<LinearFeedback>) -> Self {
        Self {
            starts,
            worst,
            start: None,
            best: None,
        }
    }

    /// Iteration `k` as the best iterate, if `cost` is the lowest so far.
    /// A cost that is not finite (a check's loop blew up) counts as
    /// infinite: the start is kept with it until a finite one comes.
    pub fn better(&self, k: usize, cost: f64) -> Option<BestState> {
        let cost = if cost.is_nan() { f64::INFINITY } else { cost };
        let better = self.best.as_ref().is_none_or(|(_, b)| cost < b.cost);
        better.then_some(BestState { iteration: k, cost })
    }

    /// Keep `networks` as the best iterate.
    pub fn keep(&mut self, networks: Networks, state: BestState) {
        self.best = Some((networks, state));
    }

    /// Which iterate is the best, for the checkpoint's state.
    pub fn best(&self) -> Option<BestState> {
        self.best.as_ref().map(|(_, b)| *b)
    }

    /// Write the best iterate's networks into a checkpoint folder.
    pub fn save(&self, folder: &Path) -> Result<()> {
        match &self.best {
            Some((best, _)) => best.save(folder, BEST_SUFFIX),
            None => Ok(()),
        }
    }

    /// Take back the best iterate of a checkpoint folder (`template`: the
    /// networks its records are read into).
    pub fn restore(
        &mut self,
        folder: &Path,
        best: Option<BestState>,
        template: Networks,
    ) -> Result<()> {
        self.best = match best {
            Some(best) => Some((template.load(folder, BEST_SUFFIX)?, best)),
            None => None,
        };
        Ok(())
    }
}

impl Trainer {
    /// Roll the current pair out for new value targets, where iteration
    /// `k` is due (counted in the agents' step's time).
    pub(super) fn refresh_targets(&mut self, k: usize) {
        let Some(targets) = &self.targets else {
            return;
        };
        if !targets.due(k) {
            return;
        }
        let (value, law) = (self.value.network.valid(), self.law().valid());
        let disturbance = self.disturbance.as_ref().map(|d| d.network.valid());
        let (agents, starts) = (self.state_set.states(), self.monitor.starts.clone());
        let dt = targets.config().dt.unwrap_or(self.experiment.state_set.dt);
        let (plant, space, compute) = (self.plant.as_ref(), self.state_set.space(), &self.compute);
        let pair = TargetPair {
            plant,
            value: &value,
            law: &law,
            disturbance: disturbance.as_ref(),
            space,
            dt,
        };
        if let Some(targets) = &mut self.targets {
            targets.refresh(&pair, &agents, &starts, compute);
        }
    }

    /// Keep the networks as the best iterate if `cost` is the lowest so far.
    pub(super) fn keep_if_best(&mut self, k: usize, cost: f64) {
        if let Some(state) = self.monitor.better(k, cost) {
            self.monitor.keep(self.networks(), state);
        }
    }

    /// The value check of the current networks (docs/design.md, "What a run shows:
    /// diagnostics and the value check").
    pub fn value_check(&self) -> ValueCheck {
        self.value_check_at(self.experiment.state_set.dt)
    }

    /// The value check by Euler steps of `dt` (the state set's, or half of
    /// it for the end's step check).
    pub fn value_check_at(&self, dt: f64) -> ValueCheck {
        value_check::run(
            self.plant.as_ref(),
            &self.value.network.valid(),
            &self.law().valid(),
            self.disturbance
                .as_ref()
                .map(|d| d.network.valid())
                .as_ref(),
            self.monitor.worst.as_ref(),
            self.monitor.starts.clone(),
            self.experiment.value_check.rollout_horizon(dt),
        )
    }
}
