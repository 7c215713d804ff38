//! What the loop holds against the cost the closed loop pays (docs/design.md
//! "What a run shows: diagnostics and the value check" and "The best iterate
//! and the start"): the value check, the best
//! iterate it picks, and the value targets' refresh.

use burn::module::Module;

use super::Trainer;
use super::checkpoint::BestState;
use crate::iteration::value_check::{self, ValueCheck};
use crate::iteration::value_targets::TargetPair;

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
        let (value, law) = (self.value.valid(), self.law().valid());
        let disturbance = self.disturbance.as_ref().map(|d| d.network.valid());
        let (agents, starts) = (self.state_set.states(), self.check_starts.clone());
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
    /// A cost that is not finite (a check's loop blew up) counts as
    /// infinite: the start is kept with it until a finite one comes.
    pub(super) fn keep_if_best(&mut self, k: usize, cost: f64) {
        let cost = if cost.is_nan() { f64::INFINITY } else { cost };
        if self.best.as_ref().is_none_or(|(_, b)| cost < b.cost) {
            let state = BestState { iteration: k, cost };
            self.best = Some((self.networks(), state));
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
            &self.value.valid(),
            &self.law().valid(),
            self.disturbance
                .as_ref()
                .map(|d| d.network.valid())
                .as_ref(),
            self.check_worst.as_ref(),
            self.check_starts.clone(),
            self.experiment.value_check.rollout_horizon(dt),
        )
    }
}
