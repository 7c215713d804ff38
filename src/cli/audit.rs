//! `tpi audit`: how robust controllers are against the worst disturbance a
//! gradient search finds (worst-case cost from starts, attained L2 gain),
//! as a table, `audit.json`, `audit.csv` and figures.

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::evaluation::audit::{
    AuditSettings, Audits, DEFAULT_HORIZON, Starts, StepRule, state_maps,
};
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};
use crate::io::audit::{AuditHeader, table, write};
use crate::io::controller::{ControllerSpec, audit_specs};
use crate::iteration::closed_loop::Integrator;
use crate::trainer::checkpoint;

/// The controllers a command drives side by side, and their plant.
#[derive(Debug, Args)]
pub struct ControllerArgs {
    /// A controller: a run folder, checkpoint folder or export file (.safetensors or
    /// .onnx); `riccati` (the linearisation's game controller, saturated as the policy's
    /// head would be); `greedy:RUN` (the greedy law of a run's value); or
    /// `formula:EXPR` (one formula per control in the state names, separated by `;`).
    /// Repeat for several side by side.
    #[arg(
        long = "controller",
        short,
        required = true,
        allow_hyphen_values = true
    )]
    pub controllers: Vec<String>,
    /// The experiment (built-in name or TOML file); default: the first trained
    /// controller's.
    #[arg(long, short)]
    pub experiment: Option<String>,
}

impl ControllerArgs {
    /// The controllers parsed, and the experiment: `--experiment`, else the
    /// first trained controller's.
    pub fn parsed(&self) -> Result<(Vec<ControllerSpec>, Experiment)> {
        let specs = self
            .controllers
            .iter()
            .map(|c| ControllerSpec::parse(c))
            .collect::<Result<Vec<_>>>()?;
        let experiment = experiment_of(self.experiment.as_deref(), &specs)?;
        Ok((specs, experiment))
    }
}

/// Arguments of `tpi audit`.
#[derive(Debug, Args)]
pub struct AuditArgs {
    #[command(flatten)]
    controllers: ControllerArgs,
    /// Starts of the worst-case cost: a number of states drawn from the experiment's
    /// initial distribution (with --seed; default 64), or a file with one state per
    /// line, comma-separated.
    #[arg(long)]
    starts: Option<String>,
    /// Seed of the drawn starts and the random restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Horizon T of every rollout (s).
    #[arg(long, default_value_t = DEFAULT_HORIZON)]
    horizon: f64,
    /// Step (s); the disturbance is constant over each. Default: the finest of the
    /// controllers' faithful steps (each from its loop's linearisations and the
    /// integrator's stability region, at most T/200 and, for a trained controller, its
    /// training step), one for all so that they compare (a finer step is a finer
    /// disturbance), checked at half of it and halved (up to twice) where the figures
    /// move by more than 1% there.
    #[arg(long)]
    dt: Option<f64>,
    /// Integrator of the closed loop (`euler` is the training's).
    #[arg(long, value_enum)]
    integrator: Option<Integrator>,
    /// Signals searched per start (the first from the linearisation's worst disturbance,
    /// the others random; default 1) and per amplitude (at least three: a constant, a
    /// sine, the linearised loop's worst input where it is stable, then noise).
    #[arg(long)]
    restarts: Option<usize>,
    /// Bound |w_i| <= W (one value, or one per disturbance, comma-separated; `none` for
    /// unbounded). Default: the disturbance network's scale where its head is tanh.
    #[arg(long)]
    w_max: Option<String>,
    /// Amplitudes r = |w|_2 of the gain search, comma-separated. Default: 1, 3, 10, 30
    /// and 100% of W sqrt(T) (a constant w at the bound) where w is bounded, else 0.1, 1.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    amplitudes: Option<Vec<f64>>,
    /// Evaluations (rollout, forward and backward) per ascent (default 30).
    #[arg(long)]
    steps: Option<usize>,
    /// Relative gain per step under which an ascent has converged (default 1e-4).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Search the worst-case cost at T/2 too, and note the starts where the horizon
    /// changes it by more than 1% (the gain is always searched at T/2 too: that gives
    /// its note and its extrapolation in T).
    #[arg(long)]
    check_horizon: bool,
    /// Folder for audit.json, audit.csv, audit.md and the figures (default: `audit/` in
    /// the first trained controller's run folder, else `checkpoints/audit-<experiment>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object (audit.json's content) instead of the tables.
    #[arg(long)]
    json: bool,
}

pub(super) fn positive(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::input(format!(
            "--{name} {v}: expected a positive number"
        )))
    }
}

/// Parse `--starts`: a count, or a file of comma-separated states.
fn parse_starts(text: &str, seed: u64) -> Result<Starts> {
    if let Ok(count) = text.parse::<usize>() {
        if count == 0 {
            return Err(Error::input("--starts 0: expected at least one start"));
        }
        return Ok(Starts::Drawn { count, seed });
    }
    let path = Path::new(text);
    let content = std::fs::read_to_string(path).map_err(|e| {
        Error::input(format!(
            "--starts `{text}`: neither a number of starts nor a readable file ({e})"
        ))
    })?;
    let states = content
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, line)| {
            line.split(',')
                .map(|v| {
                    v.trim()
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            Error::input(format!(
                                "{text}: line {}: `{}` is not a finite number",
                                i + 1,
                                v.trim()
                            ))
                        })
                })
                .collect::<Result<Vec<f64>>>()
        })
        .collect::<Result<Vec<_>>>()?;
    if states.is_empty() {
        return Err(Error::input(format!("{text}: no states in the file")));
    }
    Ok(Starts::Given(states))
}

/// `--w-max`: `none`, one value, or one per disturbance.
fn parse_w_max(
    text: Option<&str>,
    q: usize,
    default: Option<Vec<f64>>,
) -> Result<Option<Vec<f64>>> {
    let Some(text) = text else {
        return Ok(default);
    };
    if text == "none" {
        return Ok(None);
    }
    let values = text
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x > 0.0)
        })
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| {
            Error::input(format!(
                "--w-max `{text}`: expected positive numbers or `none`"
            ))
        })?;
    match values.len() {
        1 => Ok(Some(vec![values[0]; q])),
        k if k == q => Ok(Some(values)),
        k => Err(Error::input(format!(
            "--w-max `{text}`: got {k} values, the plant has {q} disturbances"
        ))),
    }
}

/// The experiment: `--experiment`'s `name`, else the first trained controller's.
fn experiment_of(name: Option<&str>, specs: &[ControllerSpec]) -> Result<Experiment> {
    if let Some(name) = name {
        return Experiment::load(name);
    }
    for spec in specs {
        if let Some(e) = spec.experiment()? {
            return Ok(e);
        }
    }
    Err(Error::input(
        "--experiment: needed to know the plant (no controller given is a checkpoint or an export of a built-in experiment)",
    ))
}

/// Parse, audit every controller, print and write.
pub fn run(args: AuditArgs) -> Result<()> {
    let (specs, experiment) = args.controllers.parsed()?;
    let horizon = positive("horizon", args.horizon)?;
    let settings = settings(&args, &experiment, horizon)?;
    let bar = ProgressBar::new(settings.ascent.steps as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:50} {bar:25} {pos}/{len} evaluations")
            .expect("valid template"),
    );
    let mut progress = |what: &str, k: usize, best: f64| {
        bar.set_position(k as u64);
        bar.set_message(format!("{what}: best {best:.4}"));
    };
    let Audits {
        target,
        starts,
        controllers,
        audits,
    } = audit_specs(&specs, experiment, &settings, &mut progress)?;
    bar.finish_and_clear();
    let folder = match &args.out {
        Some(out) => out.clone(),
        None => default_folder(&specs, &target.experiment.name, "audit")?,
    };
    let header = AuditHeader::new(&target, &settings, starts.len());
    let maps = state_maps(&target, &controllers);
    let written = write(&folder, &header, &audits, &maps)?;
    let json = &written.files[0];
    if args.json {
        let text = std::fs::read_to_string(json).map_err(|e| Error::io(json, e))?;
        println!("{text}");
    } else {
        println!("{}", table(&header, &audits));
        println!(
            "wrote {} files in {}",
            written.files.len(),
            folder.display()
        );
    }
    for failure in &written.failed {
        eprintln!("warning: {failure}");
    }
    Ok(())
}

/// The settings: the defaults for the experiment, with the arguments given.
fn settings(args: &AuditArgs, experiment: &Experiment, horizon: f64) -> Result<AuditSettings> {
    let mut settings = AuditSettings::defaults(experiment, horizon);
    if let Some(dt) = args.dt {
        settings.dt = positive("dt", dt)?;
        settings.step = StepRule::Given;
    }
    if settings.dt > horizon {
        return Err(Error::input(format!(
            "--dt {}: expected a step no longer than the horizon ({horizon} s)",
            settings.dt
        )));
    }
    if let Some(i) = args.integrator {
        settings.integrator = i;
    }
    if let Some(text) = &args.starts {
        settings.starts = parse_starts(text, args.seed)?;
    } else if let Starts::Drawn { seed, .. } = &mut settings.starts {
        *seed = args.seed;
    }
    if let Some(r) = args.restarts {
        settings.restarts = r.max(1);
    }
    let q = experiment.plant.dims().q;
    settings.w_max = parse_w_max(args.w_max.as_deref(), q, settings.w_max.take())?;
    if let Some(a) = &args.amplitudes {
        if let Some(bad) = a.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
            return Err(Error::input(format!(
                "--amplitudes: {bad} is not a positive amplitude"
            )));
        }
        settings.amplitudes = a.clone();
    } else if args.w_max.is_some() {
        settings.amplitudes = settings.default_amplitudes();
    }
    if let Some(steps) = args.steps {
        if steps == 0 {
            return Err(Error::input("--steps 0: expected at least one evaluation"));
        }
        settings.ascent.steps = steps;
    }
    if let Some(t) = args.tolerance {
        settings.ascent.tolerance = positive("tolerance", t)?;
    }
    settings.horizon_check = args.check_horizon;
    Ok(settings)
}

/// `kind/` in the first trained controller's run folder, else
/// `checkpoints/<kind>-<experiment>`.
pub(super) fn default_folder(
    specs: &[ControllerSpec],
    experiment: &str,
    kind: &str,
) -> Result<PathBuf> {
    for spec in specs {
        if let ControllerSpec::Trained(path) = spec
            && !path.is_file()
        {
            return Ok(checkpoint::run_folder(path)?.join(kind));
        }
    }
    Ok(PathBuf::from(format!("checkpoints/{kind}-{experiment}")))
}
