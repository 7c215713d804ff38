//! The run's bookkeeping: its checkpoint written (the networks, their
//! optimisers, the average, the best iterate and `state.json`), and taken
//! back into a trainer by a resume or a rollback, bit for bit
//! (docs/design.md "Checkpoints and exports" and "The safety net: rollback on a blow-up").

use std::path::Path;

use super::Trainer;
use super::checkpoint::{self, CheckpointState};
use super::players::Control;
use crate::approximator::integral;
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};
use crate::iteration::optimizer::Averages;
use crate::iteration::value_targets::Targets;

impl Trainer {
    /// Write this run's checkpoint into `folder` (the caller makes it atomic,
    /// see [`crate::trainer::checkpoint`]): the networks, their optimiser states and
    /// everything else the next iteration reads.
    pub fn write_checkpoint(&self, folder: &Path) -> Result<()> {
        self.networks().save(folder, "")?;
        self.value.save(folder)?;
        if let Control::Network(player) = &self.control {
            player.save(folder)?;
        }
        if let Some(d) = &self.disturbance {
            d.save(folder)?;
        }
        if let Some(a) = &self.average {
            a.save(folder)?;
        }
        self.monitor.save(folder)?;
        checkpoint::write_state(
            folder,
            &CheckpointState {
                tpi_version: env!("CARGO_PKG_VERSION").to_string(),
                iteration: self.iteration,
                experiment: self.experiment.clone(),
                rng: self.rng.clone(),
                agents: self.state_set.snapshot(),
                average: self.average.as_ref().map(Averages::state),
                integral: self.integral.as_ref().map(integral::Window::snapshot),
                targets: self.targets.as_ref().and_then(Targets::snapshot),
                best: self.monitor.best(),
                rollback: Some(self.rollback.clone()),
            },
        )
    }

    /// Continue from a checkpoint folder and its state (read by
    /// [`checkpoint::read_state`]). `experiment` is the run's, possibly
    /// with settings changed that do not change the problem (iterations,
    /// checkpointing); the caller checks that.
    pub fn resume(folder: &Path, state: CheckpointState, experiment: &Experiment) -> Result<Self> {
        let mut trainer = Trainer::new(experiment)?;
        trainer.restore(folder, state)?;
        Ok(trainer)
    }

    /// Take everything a checkpoint holds into this trainer (a resume's
    /// fresh one, or a running one that rolls back): networks, optimiser
    /// states, average, agents, best iterate, integral window, the
    /// detector, the generator and the iteration. What the experiment alone
    /// makes (the plant, the prior's constants, the check's starts) stays.
    pub(super) fn restore(&mut self, folder: &Path, state: CheckpointState) -> Result<()> {
        let loaded = self.networks().load(folder, "")?;
        self.value.restore(loaded.value, folder)?;
        if let (Control::Network(player), Some(policy)) = (&mut self.control, loaded.policy) {
            player.restore(policy, folder)?;
        }
        if let (Some(d), Some(network)) = (&mut self.disturbance, loaded.disturbance) {
            d.restore(network, folder)?;
        }
        if let Some(a) = &mut self.average {
            let counts = state.average.ok_or_else(|| {
                Error::input(format!(
                    "{}: no iterate average in this checkpoint, but the experiment asks for one (optimizer.average)",
                    folder.join(checkpoint::STATE_FILE).display()
                ))
            })?;
            a.restore(folder, counts)?;
        }
        self.state_set.restore(&state.agents, &self.compute).ok_or_else(|| {
            Error::input(format!(
                "{}: the agents do not match the experiment's state set (number of agents or states)",
                folder.join(checkpoint::STATE_FILE).display()
            ))
        })?;
        let template = self.networks();
        self.monitor.restore(folder, state.best, template)?;
        if let Some(window) = &mut self.integral {
            *window = integral::Window::new(window.config(), self.experiment.state_set.dt);
            if let Some(snapshot) = &state.integral {
                window.restore(snapshot, self.plant.dims().n, &self.compute);
            }
        }
        if let Some(targets) = &mut self.targets {
            targets.clear();
            if let Some(snapshot) = &state.targets {
                targets.restore(snapshot, &self.compute);
            }
        }
        self.next_control = None;
        self.rollback = state.rollback.unwrap_or_default();
        self.rng = state.rng;
        self.iteration = state.iteration;
        Ok(())
    }
}
