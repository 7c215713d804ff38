//! The training loop: iterations on the run's own thread pool, checkpoints
//! at their cadence and at the end, a rollback to the last healthy
//! checkpoint on a blow-up (`crate::iteration::rollback`), a stop on request (Ctrl-C) with a
//! checkpoint, and an observer that sees every iteration (progress, metrics).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use super::{IterationReport, Trainer};
use crate::foundation::error::{Error, Result};
use crate::foundation::parallel::in_pool;
use crate::iteration::rollback::{Alarm, Event};
use crate::trainer::checkpoint;

/// What the caller of [`Trainer::run`] does alongside the loop.
pub trait Observer: Send {
    /// After each iteration; an error stops the run.
    fn iteration(&mut self, trainer: &Trainer, report: &IterationReport) -> Result<()>;

    /// Before each checkpoint is written, so that what the observer writes
    /// (the metrics) is on disk with it.
    fn before_checkpoint(&mut self) -> Result<()> {
        Ok(())
    }

    /// After a rollback: the iterations after `event.to` are undone.
    fn rolled_back(&mut self, _event: &Event) -> Result<()> {
        Ok(())
    }
}

/// An observer that keeps nothing.
impl Observer for () {
    fn iteration(&mut self, _: &Trainer, _: &IterationReport) -> Result<()> {
        Ok(())
    }
}

/// Where and how often a run writes its checkpoints.
#[derive(Debug, Clone, Copy)]
pub struct Checkpoints<'a> {
    /// The run folder.
    pub run: &'a Path,
    /// Iterations between checkpoints.
    pub every: usize,
    /// Checkpoints kept (the newest).
    pub keep: usize,
}

impl<'a> Checkpoints<'a> {
    /// The experiment's cadence, into the run folder `run`.
    pub fn of(trainer: &Trainer, run: &'a Path) -> Self {
        let e = trainer.experiment();
        Self {
            run,
            every: e.checkpoint_every,
            keep: e.keep_checkpoints,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every iteration ran (and the last checkpoint, if any, is `checkpoint`).
    Finished {
        /// The final checkpoint.
        checkpoint: Option<PathBuf>,
    },
    /// Stopped on request after an iteration, with a checkpoint of it
    /// (if the run writes checkpoints).
    Interrupted {
        /// The iteration it stopped after.
        iteration: usize,
        /// Its checkpoint.
        checkpoint: Option<PathBuf>,
    },
}

impl Trainer {
    /// Iterate up to iteration `until` on the run's own thread pool
    /// ([`in_pool`]). With `checkpoints`, write one at their cadence and at
    /// the end; when `stop` is set, finish the iteration, write a checkpoint
    /// and return [`Outcome::Interrupted`]. A divergence or an observer's
    /// error ends the run with that error; the checkpoints written so far stay.
    pub fn run(
        &mut self,
        until: usize,
        checkpoints: Option<Checkpoints>,
        stop: Option<&AtomicBool>,
        observer: &mut dyn Observer,
    ) -> Result<Outcome> {
        let backend = self.experiment().backend;
        let save =
            |trainer: &mut Trainer, observer: &mut dyn Observer| -> Result<Option<PathBuf>> {
                let Some(c) = checkpoints else {
                    return Ok(None);
                };
                observer.before_checkpoint()?;
                let k = trainer.iteration();
                if trainer.rollback.healthy(&trainer.experiment.rollback) {
                    trainer.rollback.healthy_checkpoint = Some(k);
                }
                let protect = trainer.rollback.healthy_checkpoint;
                checkpoint::write(c.run, k, (c.keep, protect), |folder| {
                    trainer.write_checkpoint(folder)
                })
                .map(Some)
            };
        in_pool(backend, || {
            while self.iteration() < until {
                let report = match self.iterate() {
                    Ok(report) => report,
                    Err(Error::Diverged(m)) => {
                        match self.roll_back(checkpoints, (self.iteration + 1, &m), observer)? {
                            true => continue,
                            false => return Err(Error::Diverged(m)),
                        }
                    }
                    Err(e) => return Err(e),
                };
                observer.iteration(self, &report)?;
                let config = self.experiment.rollback;
                let mean_l = report.diagnostics.mean_utility;
                if let Alarm::Rise(ratio) =
                    self.rollback.observe(&config, report.mean_abs_h, mean_l)
                {
                    let reason = format!(
                        "mean|H| over the last {} iterations {ratio:.2}x its lowest",
                        config.window
                    );
                    if self.roll_back(checkpoints, (report.iteration, &reason), observer)? {
                        continue;
                    }
                }
                let k = report.iteration;
                if stop.is_some_and(|s| s.load(Ordering::SeqCst)) {
                    return Ok(Outcome::Interrupted {
                        iteration: k,
                        checkpoint: save(self, observer)?,
                    });
                }
                if checkpoints.is_some_and(|c| k.is_multiple_of(c.every)) && k < until {
                    save(self, observer)?;
                }
            }
            Ok(Outcome::Finished {
                checkpoint: save(self, observer)?,
            })
        })
    }

    /// Go back to the newest healthy checkpoint, read as a resume reads it,
    /// with the policy and disturbance rates lowered, and drop the abandoned
    /// stretch's checkpoints; the blow-up was seen at iteration `detected`
    /// for `reason`. `false` when there is nowhere to go (no checkpoints,
    /// none healthy, rollbacks used up or off).
    fn roll_back(
        &mut self,
        checkpoints: Option<Checkpoints>,
        (detected, reason): (usize, &str),
        observer: &mut dyn Observer,
    ) -> Result<bool> {
        let config = self.experiment.rollback;
        let (Some(c), Some(to)) = (checkpoints, self.rollback.target(&config)) else {
            return Ok(false);
        };
        let folder = c.run.join(checkpoint::folder_name(to));
        let state = checkpoint::read_state(&folder)?;
        let event = Event {
            detected,
            to,
            reason: reason.to_string(),
            rate_scale: self.rollback.rate_scale * config.rate_factor,
        };
        let mut events = std::mem::take(&mut self.rollback.events);
        events.push(event.clone());
        // In place: no second trainer (memory) nor a second calibration.
        self.restore(&folder, state)?;
        self.rollback.rate_scale = event.rate_scale;
        self.rollback.events = events;
        checkpoint::remove_after(c.run, to)?;
        observer.rolled_back(&event)?;
        Ok(true)
    }
}
