//! The training loop: iterations on the run's own thread pool, checkpoints
//! at their cadence and at the end, a stop on request (Ctrl-C) with a
//! checkpoint, and an observer that sees every iteration (progress, metrics).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use super::{IterationReport, Trainer, in_pool};
use crate::error::Result;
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
        let save = |trainer: &Trainer, observer: &mut dyn Observer| -> Result<Option<PathBuf>> {
            let Some(c) = checkpoints else {
                return Ok(None);
            };
            observer.before_checkpoint()?;
            checkpoint::write(c.run, trainer.iteration(), c.keep, |folder| {
                trainer.write_checkpoint(folder)
            })
            .map(Some)
        };
        in_pool(backend, || {
            while self.iteration() < until {
                let report = self.iterate()?;
                observer.iteration(self, &report)?;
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
}
