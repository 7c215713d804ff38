//! `tpi train`: run TPI (or DGPI) on an experiment, with a progress bar, and
//! write the run folder (resolved experiment, metrics, weights, summary).

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::gare::fmt_vec;
use crate::app::run::{Answer, Run};
use crate::experiment::{Algorithm, Experiment};
use crate::foundation::compute::{BackendKind, Precision};
use crate::foundation::error::{Error, Result};
use crate::iteration::rollback::Event;
use crate::trainer::checkpoint;
use crate::trainer::{IterationReport, Observer, Trainer};

/// `--experiment`'s help: the built-in names from the table that loads them.
pub fn experiment_help() -> String {
    format!(
        "Built-in experiment name ({}) or path to a TOML file",
        crate::experiment::builtin_names().join(", ")
    )
}

/// Arguments of `tpi train`; every override replaces the experiment file's value.
#[derive(Debug, Args)]
pub struct TrainArgs {
    #[arg(long, short, required_unless_present = "resume", help = experiment_help())]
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
    /// Run folder (default: a new folder under `checkpoints/`, named after the experiment and
    /// the start time). A folder that holds a run is refused: continue it with `--resume`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Start the run afresh in an `--out` folder that holds a run: the old run is deleted.
    #[arg(long, requires = "out")]
    force: bool,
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
    /// Train the value network without the Riccati prior (`V = s(x)`, the paper's; an MLP value only).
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
        if self.no_prior {
            e.drop_prior().map_err(|(field, what)| {
                Error::input(format!("{source} with --no-prior: field `{field}`: {what}"))
            })?;
        }
        if self.no_symmetry {
            e.drop_symmetry();
        }
        if e.algorithm == Algorithm::Dgpi && self.algorithm.is_some() && !e.name.ends_with("-dgpi")
        {
            e.name.push_str("-dgpi");
        }
        e.check(&format!("{source} with the command-line overrides"))?;
        Ok(e)
    }

    /// A fresh run of the experiment `name` with the overrides.
    fn start(&self, name: &str) -> Result<Run> {
        let experiment = self.apply_overrides(Experiment::load(name)?, name)?;
        Run::start(
            experiment,
            name,
            self.out.as_deref(),
            !self.no_check,
            self.force,
        )
    }

    /// A resumed run: the checkpoint's experiment (or `--experiment`'s) with
    /// the overrides, which may not change the problem.
    fn resume(&self, path: &Path) -> Result<Run> {
        let folder = checkpoint::resolve(path)?;
        let saved = checkpoint::read_state(&folder)?;
        let source = folder.display().to_string();
        let base = match &self.experiment {
            Some(name) => Experiment::load(name)?,
            None => saved.experiment.clone(),
        };
        let experiment = self.apply_overrides(base, &source)?;
        Run::resume(
            &folder,
            &saved,
            experiment,
            self.out.as_deref(),
            !self.no_check,
            self.force,
        )
    }
}

fn set<T>(field: &mut T, value: Option<T>) {
    if let Some(value) = value {
        *field = value;
    }
}

/// A setting as it is typed on the command line (`tpi`, `flex`, `f32`).
pub(super) fn typed(value: impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map_or_else(String::new, |v| v.get_name().to_string())
}

/// Train (or resume) and write the run folder.
pub fn run(args: TrainArgs) -> Result<()> {
    let run = match (&args.resume, &args.experiment) {
        (Some(path), _) => args.resume(path)?,
        (None, Some(name)) => args.start(name)?,
        (None, None) => unreachable!("clap requires --experiment without --resume"),
    };
    let (experiment, first) = (run.experiment().clone(), run.iteration());
    eprintln!(
        "training `{}` ({}): iterations {}..{}, {} agents, seed {}, {} {}; run folder {}",
        experiment.name,
        typed(experiment.algorithm),
        first + 1,
        experiment.iterations,
        experiment.state_set.agents,
        experiment.seed,
        typed(experiment.backend),
        typed(experiment.precision),
        run.folder().display()
    );
    if let Some(prior) = run.prior() {
        let floor = match prior.form.takes_floor() {
            true => format!(", floor {}", prior.floor),
            false => String::new(),
        };
        eprintln!(
            "value prior: V = q g(s), q = (x - x_e)' P (x - x_e), form `{}`, c = {:.4}{floor}",
            prior.form.name(),
            prior.scale
        );
    }
    if let Some(blend) = run.blend() {
        eprintln!(
            "value: V = c q + s (m - c q), s = q / (q + q0), m = (x - x_e)' M (x - x_e) learnt from M = c P, c = {:.4}, q0 = {}",
            blend.scale, blend.width
        );
    }
    let stop = super::stop_on_ctrl_c();
    let folder = run.folder().to_path_buf();
    let mut progress = Progress {
        bar: progress_bar((experiment.iterations - first) as u64, args.quiet),
        first,
        last: experiment.iterations,
        check: None,
    };
    let summary = run.train(Some(stop), &mut progress);
    progress.bar.finish_and_clear();
    let summary = summary?;
    let last = summary.last;
    let done = match first {
        0 => format!("{} iterations", last.iteration),
        _ => format!(
            "iterations {}..{} (resumed at {first})",
            first + 1,
            last.iteration
        ),
    };
    println!(
        "done: {done} in {:.2} s (median {:.3} ms/iteration); final mean|H| {:.4e}, mean H {:+.4e}",
        summary.wall_seconds, summary.median_ms, last.mean_abs_h, last.mean_h
    );
    summary.answers.iter().for_each(print_answer);
    println!("{}", summary.verdict.line());
    if let Some(note) = summary.check_step.note() {
        println!("value check: {note}");
    }
    if let Some(last) = summary.rollbacks.last() {
        println!(
            "{} rollback(s); policy and disturbance rates x{} from iteration {} (summary.json `rollbacks`)",
            summary.rollbacks.len(),
            last.rate_scale,
            last.to
        );
    }
    println!("learning curves: {}", summary.learning_curves.display());
    println!("run folder: {}", folder.display());
    Ok(())
}

/// The progress bar, fed by the training loop.
struct Progress {
    bar: ProgressBar,
    /// The iterations done before this invocation (a resumed checkpoint's).
    first: usize,
    last: usize,
    /// The latest value check's median `J / V`.
    check: Option<f64>,
}

impl Observer for Progress {
    fn iteration(&mut self, _: &Trainer, report: &IterationReport) -> Result<()> {
        self.bar.inc(1);
        if let Some(c) = &report.value_check {
            self.check = Some(c.median_ratio);
        }
        if report.iteration.is_multiple_of(10) || report.iteration == self.last {
            let d = &report.diagnostics;
            let level = d
                .network_level
                .map_or(String::new(), |s| format!("  s {s:.3}"));
            let check = self
                .check
                .map_or(String::new(), |r| format!("  J/V {r:.2}"));
            self.bar.set_message(format!(
                "mean|H| {:.3e}  mean H {:+.3e}  H>0 {:.0}%{level}{check}  {:.1} ms/it",
                report.mean_abs_h,
                report.mean_h,
                100.0 * d.positive_share,
                report.milliseconds
            ));
        }
        Ok(())
    }

    fn rolled_back(&mut self, event: &Event) -> Result<()> {
        self.bar
            .set_position(event.to.saturating_sub(self.first) as u64);
        // Printed even when the bar is hidden (--quiet, no terminal).
        self.bar.suspend(|| eprintln!("{event}"));
        Ok(())
    }
}

/// The errors against the exact answer, as lines.
fn print_answer(answer: &Answer) {
    let tag = answer
        .label
        .as_ref()
        .map_or(String::new(), |l| format!(" ({l})"));
    if let Some(c) = &answer.riccati {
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
    }
    if let Some(c) = &answer.exact {
        let each = |each: &[f64]| match each.len() {
            1 => String::new(),
            _ => format!(
                " ({})",
                each.iter()
                    .map(|e| format!("{:.3}%", 100.0 * e))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        println!(
            "against the exact solution {0} (relative RMS){4}: u {1:.3}%{5}, V {2:.3}%{3}",
            c.over,
            100.0 * c.u_relative_rms,
            100.0 * c.v_relative_rms,
            c.w_relative_rms
                .map_or(String::new(), |w| format!(", w {:.3}%", 100.0 * w)),
            tag,
            each(&c.u_each_relative_rms)
        );
        if let Some(l) = &c.linearised {
            println!(
                "  the linearisation alone: its saturated Riccati controller u {:.3}%{}, its q V {:.3}%",
                100.0 * l.u_relative_rms,
                each(&l.u_each_relative_rms),
                100.0 * l.v_relative_rms
            );
        }
    }
}

fn progress_bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} iterations  {rate}  ETA {eta}  {msg}")
            .expect("valid template")
            .with_key(
                "rate",
                |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.0}/s", state.per_sec());
                },
            ),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}
