//! A training run in its run folder, for `tpi train` and `tpi reproduce`:
//! everything that can refuse the experiment runs before the folder is
//! made; the folder then holds the resolved experiment, `metrics.csv`, the
//! checkpoints, the final networks, `summary.json` and the learning curves.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use burn::module::Module;

mod summary;

pub use summary::{AverageSummary, SUMMARY_FILE, StepSummary, SummaryFile};

use crate::approximator::{Approximator, BlendValues, Networks, PriorValues, Value, monomials};
use crate::evaluation::exact::{self, ExactComparison, LinearisedLaw};
use crate::evaluation::law::run_law;
use crate::evaluation::{RiccatiComparison, compare_with_gare, solve_gare};
use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::foundation::parallel::in_pool;
use crate::io::{MetricsWriter, RunDir, Verdict, learning_curves};
use crate::iteration::closed_loop::StepCheck;
use crate::iteration::rollback::Event;
use crate::iteration::state_set::StateSpace;
use crate::iteration::value_check::ValueCheck;
use crate::problem::plant::Exact;
use crate::trainer::checkpoint::{self, CheckpointState};
use crate::trainer::{Checkpoints, IterationReport, Observer, Outcome, Trainer};

/// A run ready to train: its experiment, folder, trainer and metrics file.
pub struct Run {
    experiment: Experiment,
    folder: RunDir,
    trainer: Trainer,
    metrics: MetricsWriter,
    /// Whether the end compares a linear plant with its game Riccati answer.
    check: bool,
}

/// The networks' errors against the exact answer, where the plant has one.
#[derive(Debug, Clone)]
pub struct Answer {
    /// Which weights: `None` for the last iterate, else the average's iterations.
    pub label: Option<String>,
    /// A linear plant's gains against the game Riccati equation's.
    pub riccati: Option<RiccatiComparison>,
    /// `nonlinear-exact`'s networks against its exact solution.
    pub exact: Option<ExactComparison>,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The last iteration's report.
    pub last: IterationReport,
    /// Wall time of the iterations of this invocation.
    pub wall_seconds: f64,
    /// Median milliseconds per iteration.
    pub median_ms: f64,
    /// Against the exact answer: the last iterate, then the average.
    pub answers: Vec<Answer>,
    /// The learning curves' figure.
    pub learning_curves: PathBuf,
    /// Whether the run settled and its value is calibrated.
    pub verdict: Verdict,
    /// The value check at the end.
    pub final_check: ValueCheck,
    /// Its costs again at half the step.
    pub check_step: StepCheck,
    /// The rollbacks of the whole run (docs/design.md, "The safety net: rollback on a blow-up").
    pub rollbacks: Vec<Event>,
}

impl Run {
    /// A fresh run of a checked experiment (`source` names it in errors) in
    /// `out`, or a new folder under `checkpoints/`. With `check`, a linear
    /// plant whose game Riccati equation has no stabilising solution is
    /// refused.
    pub fn start(
        experiment: Experiment,
        source: &str,
        out: Option<&Path>,
        check: bool,
        force: bool,
    ) -> Result<Self> {
        RunDir::check_fresh(out, force)?;
        if let Some(plant) = experiment.plant.as_linear()
            && check
        {
            solve_gare(&plant).map_err(|e| {
                Error::input(format!(
                    "{source}: {e}; there is no exact answer to train towards (--no-check trains anyway)"
                ))
            })?;
        }
        let trainer = Trainer::new(&experiment).map_err(|e| e.from_source(source))?;
        let folder = RunDir::create(out, &experiment.name, force)?;
        folder.write("experiment.toml", experiment.to_toml().as_bytes())?;
        let metrics = MetricsWriter::create(
            &folder.file("metrics.csv"),
            &weight_columns(&trainer),
            &state_names(&trainer),
        )?;
        Ok(Self {
            experiment,
            folder,
            trainer,
            metrics,
            check,
        })
    }

    /// Continue the checkpoint in `folder` (its state `saved`) with
    /// `experiment`, which may differ from the checkpoint's in settings that
    /// do not define the problem, in its run folder or in `out`.
    pub fn resume(
        folder: &Path,
        saved: &CheckpointState,
        experiment: Experiment,
        out: Option<&Path>,
        check: bool,
        force: bool,
    ) -> Result<Self> {
        let source = folder.display().to_string();
        if let Some(d) = saved.experiment.problem_difference(&experiment) {
            return Err(Error::input(format!(
                "cannot resume {source}: `{}` is {} here and {} in the checkpoint; a resumed run continues its checkpoint's problem, networks and random streams, so resume without that change, or start a new run",
                d.field, d.now, d.was
            )));
        }
        if experiment.iterations <= saved.iteration {
            return Err(Error::input(format!(
                "cannot resume {source}: it is at iteration {}; pass --iterations above that",
                saved.iteration
            )));
        }
        let home = checkpoint::run_folder(folder)?;
        let run_path = out.unwrap_or(&home);
        RunDir::check_continued(run_path, &home, force)?;
        let trainer = Trainer::resume(folder, saved.clone(), &experiment)?;
        let run = RunDir::continued(run_path, &home, force)?;
        let columns = weight_columns(&trainer);
        let metrics = MetricsWriter::resume(
            &run.file("metrics.csv"),
            &columns,
            &state_names(&trainer),
            saved.iteration,
        )?;
        run.write("experiment.toml", experiment.to_toml().as_bytes())?;
        Ok(Self {
            experiment,
            folder: run,
            trainer,
            metrics,
            check,
        })
    }

    /// The run's experiment.
    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }

    /// The iterations already done (those of a resumed checkpoint).
    pub fn iteration(&self) -> usize {
        self.trainer.iteration()
    }

    /// The run folder.
    pub fn folder(&self) -> &Path {
        self.folder.path()
    }

    /// The value prior's constants, where the value has one.
    pub fn prior(&self) -> Option<PriorValues> {
        match self.trainer.value() {
            Value::Prior(p) => Some(p.values()),
            _ => None,
        }
    }

    /// The blended value's constants and learnt `M`, where the value is one.
    pub fn blend(&self) -> Option<BlendValues> {
        match self.trainer.value() {
            Value::Blend(b) => Some(b.values()),
            _ => None,
        }
    }

    /// Train to the experiment's last iteration, then write the networks,
    /// `summary.json` and the learning curves. `observer` sees each
    /// iteration after its metrics row. When `stop` is set, the run saves a
    /// checkpoint and ends with [`Error::Interrupted`].
    pub fn train(
        mut self,
        stop: Option<&AtomicBool>,
        observer: &mut dyn Observer,
    ) -> Result<Summary> {
        let start = Instant::now();
        let mut recording = Recording {
            metrics: self.metrics,
            reports: Vec::new(),
            observer,
        };
        let checkpoints = Checkpoints::of(&self.trainer, self.folder.path());
        let until = self.experiment.iterations;
        let outcome = self
            .trainer
            .run(until, Some(checkpoints), stop, &mut recording);
        let wall_seconds = start.elapsed().as_secs_f64();
        recording.metrics.flush()?;
        let run = self.folder.path().display().to_string();
        let outcome = outcome.map_err(|e| match e {
            Error::Diverged(m) => Error::Diverged(format!(
                "{m}; the run folder {run} keeps the last checkpoint"
            )),
            other => other,
        })?;
        if let Outcome::Interrupted {
            iteration,
            checkpoint: Some(saved),
        } = outcome
        {
            return Err(Error::Interrupted(format!(
                "interrupted after iteration {iteration}; checkpoint saved in {}; continue with `tpi train --resume {run}`",
                saved.display()
            )));
        }
        // The trained networks as burn records beside the checkpoints.
        self.trainer.networks().save(self.folder.path(), "")?;
        let reports = recording.reports;
        let final_check = match &reports.last().and_then(|r| r.value_check) {
            Some(check) => *check,
            None => in_pool(self.experiment.backend, || self.trainer.value_check()),
        };
        // The check's Euler step against half of it (docs/design.md, "A faithful step").
        let dt = self.experiment.state_set.dt;
        let halved = in_pool(self.experiment.backend, || {
            self.trainer.value_check_at(dt / 2.0)
        });
        let mut figures = vec![(
            "the check's mean cost (w = 0)".to_string(),
            final_check.mean_cost,
            halved.mean_cost,
        )];
        if let (Some(a), Some(b)) = (final_check.mean_cost_disturbed, halved.mean_cost_disturbed) {
            figures.push(("the check's mean cost (trained w)".into(), a, b));
        }
        let check_step = StepCheck { dt, figures };
        let summary = Summary {
            last: reports
                .last()
                .expect("at least one iteration is run")
                .clone(),
            wall_seconds,
            median_ms: crate::app::bench::median(reports.iter().map(|r| r.milliseconds).collect()),
            answers: answers(&self.experiment, &self.trainer, self.check)?,
            learning_curves: PathBuf::new(),
            verdict: Verdict::of(self.folder.path(), &final_check, self.trainer.start_check())?,
            final_check,
            check_step,
            rollbacks: self.trainer.rollbacks().to_vec(),
        };
        let file = SummaryFile::of(&self.experiment, &self.trainer, &summary);
        self.folder.write(SUMMARY_FILE, file.to_text().as_bytes())?;
        Ok(Summary {
            learning_curves: learning_curves(self.folder.path())?,
            ..summary
        })
    }
}

/// Writes each iteration's metrics row, keeps the reports, then tells the
/// caller's observer.
struct Recording<'a> {
    metrics: MetricsWriter,
    reports: Vec<IterationReport>,
    observer: &'a mut dyn Observer,
}

impl Observer for Recording<'_> {
    fn iteration(&mut self, trainer: &Trainer, report: &IterationReport) -> Result<()> {
        self.metrics.row(report, &linear_weights(trainer))?;
        self.reports.push(report.clone());
        self.observer.iteration(trainer, report)
    }

    fn before_checkpoint(&mut self) -> Result<()> {
        self.metrics.flush()?;
        self.observer.before_checkpoint()
    }

    fn rolled_back(&mut self, event: &Event) -> Result<()> {
        self.metrics.truncate(event.to)?;
        self.reports.retain(|r| r.iteration <= event.to);
        self.observer.rolled_back(event)
    }
}

/// The last iterate's and the average's errors against the exact answer.
fn answers(experiment: &Experiment, trainer: &Trainer, check: bool) -> Result<Vec<Answer>> {
    let mut all = vec![answer(experiment, &trainer.networks(), check, None)?];
    if let Some(a) = trainer.averages()
        && let Some(first) = a.first
    {
        let label = format!("average of iterations {first}..{}", trainer.iteration());
        all.push(answer(experiment, &a.networks, check, Some(label))?);
    }
    Ok(all)
}

/// The networks' errors against the exact answer, where the plant has one
/// (a linear plant's game Riccati gains, the nonlinear game's solution).
fn answer(
    experiment: &Experiment,
    networks: &Networks,
    check: bool,
    label: Option<String>,
) -> Result<Answer> {
    let mut answer = Answer {
        label,
        riccati: None,
        exact: None,
    };
    if let Some(plant) = experiment.plant.as_linear()
        && let (Some(theta), Some(eta)) = (
            networks.policy.as_ref().and_then(|p| p.linear_weights()),
            networks
                .disturbance
                .as_ref()
                .and_then(|d| d.linear_weights()),
        )
        && (check || solve_gare(&plant).is_ok())
    {
        answer.riccati = Some(compare_with_gare(&plant, &theta, &eta)?);
    }
    let compute = Compute::new(experiment.backend, experiment.precision);
    let value = networks.value.valid();
    let policy = run_law(
        experiment,
        networks.policy.clone(),
        networks.value.clone(),
        &compute,
    )?
    .valid();
    let disturbance = networks.disturbance.as_ref().map(|d| d.valid());
    // A linear plant's answer is its Riccati gains, held above.
    if let Some(solution) = experiment.plant.exact()
        && !matches!(solution, Exact::Riccati(_))
    {
        answer.exact = Some(exact::compare(
            &solution,
            &StateSpace::new(&experiment.state_set),
            (&value, &policy, disturbance.as_ref()),
            LinearisedLaw::of(experiment),
            &compute,
        ));
    }
    Ok(answer)
}

/// Metric column names of the linear weights: omega per monomial, theta and eta per gain.
fn weight_columns(trainer: &Trainer) -> Vec<String> {
    let plant = trainer.plant();
    let labels = plant.labels();
    let states = labels.state_names();
    let mut columns = Vec::new();
    if trainer.value().linear_weights().is_some() {
        for (i, j) in monomials(states.len()) {
            columns.push(format!("omega_{}_{}", states[i], states[j]));
        }
    }
    if trainer.policy().and_then(|p| p.linear_weights()).is_some() {
        for (c, _) in &labels.controls {
            columns.extend(states.iter().map(|s| format!("theta_{c}_{s}")));
        }
    }
    if trainer
        .disturbance()
        .and_then(|d| d.linear_weights())
        .is_some()
    {
        for d in 1..=plant.dims().q {
            columns.extend(states.iter().map(|s| format!("eta_w{d}_{s}")));
        }
    }
    columns
}

/// The plant's state names, for the metrics' exits per bound.
fn state_names(trainer: &Trainer) -> Vec<String> {
    let labels = trainer.plant().labels();
    labels.state_names().iter().map(|s| s.to_string()).collect()
}

/// The linear weights of every approximator that has them, in column order.
fn linear_weights(trainer: &Trainer) -> Vec<f64> {
    [
        trainer.value().linear_weights(),
        trainer.policy().and_then(|p| p.linear_weights()),
        trainer.disturbance().and_then(|d| d.linear_weights()),
    ]
    .into_iter()
    .flatten()
    .flatten()
    .collect()
}
