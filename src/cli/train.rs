//! `tpi train`: run TPI (or DGPI) on an experiment, with a progress bar, and
//! write the run folder (resolved experiment, metrics, weights, summary).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use burn::module::Module;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use super::gare::fmt_vec;
use crate::approximator::{Approximator, Policy, Value, monomials};
use crate::approximator::{PriorConfig, ValueConfig};
use crate::compute::{BackendKind, Compute, Precision};
use crate::error::{Error, Result};
use crate::evaluation::exact;
use crate::evaluation::{compare_with_gare, solve_gare};
use crate::experiment::{Algorithm, Experiment};
use crate::io::{MetricsWriter, RunDir, checkpoint};
use crate::plant::NonlinearExactPlant;
use crate::plant::{PlantConfig, SymmetryConfig};
use crate::trainer::{Checkpoints, IterationReport, Observer, Outcome, Trainer};

/// Arguments of `tpi train`; every override replaces the experiment file's value.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Built-in experiment name (`aircraft`, `aircraft-decay`, `vehicle`) or path to a TOML file.
    #[arg(long, short, required_unless_present = "resume")]
    experiment: Option<String>,
    /// Continue from a checkpoint folder, or from the newest checkpoint of a run folder.
    /// `--iterations` may extend the run; settings that define the problem may not change.
    #[arg(long, value_name = "CHECKPOINT_OR_RUN_DIR")]
    resume: Option<PathBuf>,
    /// Iterations between checkpoints (default 500; one is also written at the end and on Ctrl-C).
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Number of newest checkpoints kept in the run folder (default 3).
    #[arg(long)]
    keep_checkpoints: Option<usize>,
    /// Run folder (default: a new folder under `checkpoints/`, named after the experiment and the start time).
    #[arg(long)]
    out: Option<PathBuf>,
    /// `tpi` (value, policy, disturbance) or `dgpi` (the paper's baseline: no disturbance, w = 0).
    #[arg(long, value_enum)]
    algorithm: Option<Algorithm>,
    /// Random seed (initial states, episode lengths, resets, initial network weights).
    #[arg(long)]
    seed: Option<u64>,
    /// Number of iterations.
    #[arg(long)]
    iterations: Option<usize>,
    /// Number of parallel agents in the state set. A run whose estimated
    /// memory (per agent: about 3 floats per hidden unit of each network and
    /// 16 per state, control and disturbance, twice with a mirror: the
    /// activations, tangents and gradients an iteration keeps at its peak)
    /// exceeds the memory available is refused before it starts.
    #[arg(long)]
    agents: Option<usize>,
    /// Learning rate of the value network.
    #[arg(long)]
    lr_value: Option<f64>,
    /// Learning rate of the control policy.
    #[arg(long)]
    lr_policy: Option<f64>,
    /// Learning rate of the disturbance policy.
    #[arg(long)]
    lr_disturbance: Option<f64>,
    /// Disturbance attenuation level gamma of the plant's utility (the value prior's P is
    /// solved again for it).
    #[arg(long)]
    gamma: Option<f64>,
    /// Train the value network without the Riccati prior (`V = s(x)`, the paper's).
    #[arg(long)]
    no_prior: bool,
    /// Use the networks as they are, without the experiment's mirror symmetry.
    #[arg(long)]
    no_symmetry: bool,
    /// Tensor backend.
    #[arg(long, value_enum)]
    backend: Option<BackendKind>,
    /// Float precision.
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// No progress bar (for scripts and logs).
    #[arg(long)]
    quiet: bool,
    /// Train a linear plant even when its game Riccati equation has no stabilising
    /// solution (gamma below the plant's H-infinity bound); the comparison with the exact
    /// answer at the end is then left out.
    #[arg(long)]
    no_check: bool,
}

impl TrainArgs {
    /// Apply the command-line overrides to an experiment and check it.
    fn apply_overrides(&self, mut e: Experiment, source: &str) -> Result<Experiment> {
        set(&mut e.checkpoint_every, self.checkpoint_every);
        set(&mut e.keep_checkpoints, self.keep_checkpoints);
        let o = &mut e.optimizer;
        set(&mut e.algorithm, self.algorithm);
        set(&mut e.seed, self.seed);
        set(&mut e.iterations, self.iterations);
        set(&mut e.state_set.agents, self.agents);
        set(&mut o.lr_value, self.lr_value);
        set(&mut o.lr_policy, self.lr_policy);
        set(&mut o.lr_disturbance, self.lr_disturbance);
        set(&mut e.backend, self.backend);
        set(&mut e.precision, self.precision);
        if let Some(gamma) = self.gamma {
            e.plant.set_gamma(gamma);
        }
        if self.no_prior
            && let ValueConfig::Mlp(mlp) = &mut e.value
        {
            mlp.prior = Some(PriorConfig::None);
        }
        if self.no_symmetry {
            e.symmetry = Some(SymmetryConfig::None);
        }
        if e.algorithm == Algorithm::Dgpi && self.algorithm.is_some() && !e.name.ends_with("-dgpi")
        {
            e.name.push_str("-dgpi");
        }
        e.check(&format!("{source} with the command-line overrides"))?;
        Ok(e)
    }

    /// A fresh run: the experiment, its new run folder and a new trainer.
    fn start(&self, name: &str) -> Result<(Experiment, RunDir, Trainer, MetricsWriter)> {
        let experiment = self.apply_overrides(Experiment::load(name)?, name)?;
        // Everything that can refuse the experiment runs before the run folder exists.
        if let PlantConfig::Linear(plant) = &experiment.plant
            && !self.no_check
        {
            solve_gare(plant).map_err(|e| {
                Error::input(format!(
                    "{name}: {e}; there is no exact answer to train towards (--no-check trains anyway)"
                ))
            })?;
        }
        let trainer = Trainer::new(&experiment).map_err(|e| e.from_source(name))?;
        let run = RunDir::create(self.out.as_deref(), &experiment.name)?;
        run.write("experiment.toml", experiment.to_toml().as_bytes())?;
        let metrics = MetricsWriter::create(&run.file("metrics.csv"), &weight_columns(&trainer))?;
        Ok((experiment, run, trainer, metrics))
    }

    /// A resumed run: the checkpoint's experiment (with the overrides, which
    /// may not change the problem), its run folder, the restored trainer.
    fn resume(&self, path: &Path) -> Result<(Experiment, RunDir, Trainer, MetricsWriter)> {
        let folder = checkpoint::resolve(path)?;
        let saved = checkpoint::read_state(&folder)?;
        let source = folder.display().to_string();
        let base = match &self.experiment {
            Some(name) => Experiment::load(name)?,
            None => saved.experiment.clone(),
        };
        let experiment = self.apply_overrides(base, &source)?;
        if let Some(field) = saved.experiment.problem_difference(&experiment) {
            return Err(Error::input(format!(
                "cannot resume {source}: `{field}` differs from the checkpoint's (its networks and agents belong to its own `{field}`)"
            )));
        }
        if experiment.iterations <= saved.iteration {
            return Err(Error::input(format!(
                "cannot resume {source}: it is at iteration {}; pass --iterations above that",
                saved.iteration
            )));
        }
        let run_path = match &self.out {
            Some(out) => out.clone(),
            None => checkpoint::run_folder(&folder)?,
        };
        let trainer = Trainer::resume(&folder, saved.clone(), &experiment)?;
        let run = RunDir::create(Some(&run_path), &experiment.name)?;
        let metrics = MetricsWriter::resume(
            &run.file("metrics.csv"),
            &weight_columns(&trainer),
            saved.iteration,
        )?;
        run.write("experiment.toml", experiment.to_toml().as_bytes())?;
        Ok((experiment, run, trainer, metrics))
    }
}

/// Set by the Ctrl-C handler; the loop finishes its iteration and saves.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

fn set<T>(field: &mut T, value: Option<T>) {
    if let Some(value) = value {
        *field = value;
    }
}

/// Train (or resume) and write the run folder.
pub fn run(args: TrainArgs) -> Result<()> {
    let (experiment, run, mut trainer, metrics) = match (&args.resume, &args.experiment) {
        (Some(path), _) => args.resume(path)?,
        (None, Some(name)) => args.start(name)?,
        (None, None) => unreachable!("clap requires --experiment without --resume"),
    };
    let first = trainer.iteration();
    eprintln!(
        "training `{}` ({:?}): iterations {}..{}, {} agents, seed {}, {:?}/{:?}; run folder {}",
        experiment.name,
        experiment.algorithm,
        first + 1,
        experiment.iterations,
        experiment.state_set.agents,
        experiment.seed,
        experiment.backend,
        experiment.precision,
        run.path().display()
    );
    // The handler can only be set once per process; a second `run` keeps the first.
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));

    let start = Instant::now();
    let mut progress = Progress {
        bar: progress_bar((experiment.iterations - first) as u64, args.quiet),
        metrics,
        reports: Vec::with_capacity(experiment.iterations - first),
        last: experiment.iterations,
    };
    let checkpoints = Checkpoints::of(&trainer, run.path());
    let outcome = trainer.run(
        experiment.iterations,
        Some(checkpoints),
        Some(&INTERRUPTED),
        &mut progress,
    );
    let wall_seconds = start.elapsed().as_secs_f64();
    progress.bar.finish_and_clear();
    progress.metrics.flush()?;
    let outcome = outcome.map_err(|e| match e {
        Error::Diverged(m) => Error::Diverged(format!(
            "{m}; the run folder {} keeps the last checkpoint",
            run.path().display()
        )),
        other => other,
    })?;
    if let Outcome::Interrupted {
        iteration,
        checkpoint: Some(saved),
    } = outcome
    {
        return Err(Error::Interrupted(format!(
            "interrupted after iteration {iteration}; checkpoint saved in {}; continue with `tpi train --resume {}`",
            saved.display(),
            run.path().display()
        )));
    }
    // The trained networks as burn records beside the checkpoints.
    trainer.networks().save(run.path(), "")?;
    summarise(
        &experiment,
        &trainer,
        &run,
        &progress.reports,
        wall_seconds,
        args.no_check,
    )
}

/// The progress bar and `metrics.csv`, fed by the training loop.
struct Progress {
    bar: ProgressBar,
    metrics: MetricsWriter,
    reports: Vec<IterationReport>,
    last: usize,
}

impl Observer for Progress {
    fn iteration(&mut self, trainer: &Trainer, report: &IterationReport) -> Result<()> {
        self.metrics.row(report, &linear_weights(trainer))?;
        self.bar.inc(1);
        if report.iteration.is_multiple_of(10) || report.iteration == self.last {
            self.bar.set_message(format!(
                "mean|H| {:.3e}  mean H {:+.3e}  {:.1} ms/it",
                report.mean_abs_h, report.mean_h, report.milliseconds
            ));
        }
        self.reports.push(*report);
        Ok(())
    }

    fn before_checkpoint(&mut self) -> Result<()> {
        self.metrics.flush()
    }
}

/// Print the end of a run and write `summary.json` and the learning curves.
fn summarise(
    experiment: &Experiment,
    trainer: &Trainer,
    run: &RunDir,
    reports: &[IterationReport],
    wall_seconds: f64,
    no_check: bool,
) -> Result<()> {
    let last = *reports.last().expect("at least one iteration is run");
    let median_ms = crate::bench::median(reports.iter().map(|r| r.milliseconds).collect());
    println!(
        "done: {} iterations in {:.2} s (median {:.3} ms/iteration); final mean|H| {:.4e}, mean H {:+.4e}",
        last.iteration, wall_seconds, median_ms, last.mean_abs_h, last.mean_h
    );
    let mut summary = json!({
        "experiment": experiment.name,
        "algorithm": experiment.algorithm,
        "iterations": last.iteration,
        "seed": experiment.seed,
        "wall_seconds": wall_seconds,
        "median_iteration_ms": median_ms,
        "final_mean_abs_h": last.mean_abs_h,
        "final_mean_h": last.mean_h,
    });
    let object = summary.as_object_mut().expect("summary is an object");
    let networks = (trainer.value(), trainer.policy(), trainer.disturbance());
    for (key, value) in answers(experiment, networks, no_check, "")? {
        object.insert(key, value);
    }
    if let Some(a) = trainer.averages()
        && let Some(first) = a.first
    {
        let label = format!("average of iterations {first}..{}", last.iteration);
        let mut average = json!({
            "setting": a.kind,
            "first_iteration": first,
            "last_iteration": last.iteration,
            "iterates": a.count,
        });
        let networks = (
            &a.networks.value,
            &a.networks.policy,
            a.networks.disturbance.as_ref(),
        );
        for (key, value) in answers(experiment, networks, no_check, &label)? {
            average[key] = value;
        }
        object.insert("average".into(), average);
    }
    let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
    run.write("summary.json", text.as_bytes())?;
    let figure = super::plot::learning_curves(run.path())?;
    println!("learning curves: {}", figure.display());
    println!("run folder: {}", run.path().display());
    Ok(())
}

/// The networks' errors against the exact answer, where the plant has one
/// (the game Riccati gains of a linear plant, the nonlinear game's solution),
/// printed (after `label`, if any) and returned as summary entries.
fn answers(
    experiment: &Experiment,
    (value, policy, disturbance): (&Value, &Policy, Option<&Policy>),
    no_check: bool,
    label: &str,
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let mut entries = serde_json::Map::new();
    let tag = if label.is_empty() {
        String::new()
    } else {
        format!(" ({label})")
    };
    if let PlantConfig::Linear(plant) = &experiment.plant
        && let (Some(theta), Some(eta)) = (
            policy.linear_weights(),
            disturbance.and_then(|d| d.linear_weights()),
        )
        && (!no_check || solve_gare(plant).is_ok())
    {
        let c = compare_with_gare(plant, &theta, &eta)?;
        println!("theta  = {}{tag}", fmt_vec(&c.theta));
        println!(
            "theta* = {}   relative error {:.4}%",
            fmt_vec(&c.theta_star),
            100.0 * c.theta_rel_error
        );
        println!("eta    = {}{tag}", fmt_vec(&c.eta));
        println!(
            "eta*   = {}   relative error {:.4}%",
            fmt_vec(&c.eta_star),
            100.0 * c.eta_rel_error
        );
        if let serde_json::Value::Object(c) =
            serde_json::to_value(&c).expect("comparison serialises")
        {
            entries.extend(c);
        }
    }
    if let PlantConfig::NonlinearExact(config) = &experiment.plant {
        let compute = Compute::new(experiment.backend, experiment.precision);
        let c = exact::compare(
            &NonlinearExactPlant::new(config),
            &value.valid(),
            &policy.valid(),
            disturbance.map(|d| d.valid()).as_ref(),
            &compute,
        );
        println!(
            "against the exact solution on a {0} x {0} grid over [-1, 1]^2 (relative RMS){4}: u {1:.3}%, V {2:.3}%{3}",
            c.grid,
            100.0 * c.u_relative_rms,
            100.0 * c.v_relative_rms,
            c.w_relative_rms
                .map_or(String::new(), |w| format!(", w {:.3}%", 100.0 * w)),
            tag
        );
        entries.insert(
            "exact".into(),
            serde_json::to_value(&c).expect("comparison serialises"),
        );
    }
    Ok(entries)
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
    if trainer.policy().linear_weights().is_some() {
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

/// The linear weights of every approximator that has them, in column order.
fn linear_weights(trainer: &Trainer) -> Vec<f64> {
    [
        trainer.value().linear_weights(),
        trainer.policy().linear_weights(),
        trainer.disturbance().and_then(|d| d.linear_weights()),
    ]
    .into_iter()
    .flatten()
    .flatten()
    .collect()
}

fn progress_bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} iterations  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("valid template"),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}
