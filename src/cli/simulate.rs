//! `tpi simulate`: any closed loop from given states, controllers side by
//! side, with no disturbance, the trained one, the audit's worst case, or a
//! signal of time; a CSV per loop, a figure, and the cost each paid.

use std::path::PathBuf;

use clap::Args;

use crate::evaluation::audit::{AuditPlant, AuditSettings, Starts, StepRule, common_step};
use crate::evaluation::simulation::{Input, simulate};
use crate::foundation::error::{Error, Result};
use crate::io::controller::load_all;
use crate::io::significant;
use crate::io::simulation::{SimulationReport, write};
use crate::iteration::closed_loop::Integrator;
use crate::problem::plant::FormulaLaw;

use super::act::parse_state;
use super::audit::{ControllerArgs, default_folder, positive};

/// Arguments of `tpi simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    controllers: ControllerArgs,
    /// A start, comma-separated in the plant's state order; repeat for several.
    /// Default: --starts states drawn from the experiment's initial distribution.
    #[arg(long, allow_hyphen_values = true)]
    state: Vec<String>,
    /// How many starts to draw where no --state is given (with --seed).
    #[arg(long, default_value_t = 4)]
    starts: usize,
    /// Seed of the drawn starts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The disturbance: `zero`; `trained` (a TPI run's w(x)); `worst` (the audit's worst
    /// signal from each start); `formula:EXPR` (one formula per disturbance in `t`, the
    /// time in s, separated by `;`); or a CSV file with a header, `t` first, then one
    /// column per disturbance, interpolated linearly in t (held outside its range).
    #[arg(long, short, default_value = "zero", allow_hyphen_values = true)]
    disturbance: String,
    /// Horizon (s).
    #[arg(long, default_value_t = crate::evaluation::audit::DEFAULT_HORIZON)]
    horizon: f64,
    /// Step (s). Default: the audit's, the finest of the controllers' faithful steps.
    #[arg(long)]
    dt: Option<f64>,
    /// Integrator of the closed loop.
    #[arg(long, value_enum, default_value = "rk4")]
    integrator: Integrator,
    /// Folder for the CSVs, simulate.png and simulate.json (default: `simulate/` in the
    /// first trained controller's run folder, else `checkpoints/simulate-<experiment>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print simulate.json instead of the table.
    #[arg(long)]
    json: bool,
}

/// Simulate, print the costs and write the files.
pub fn run(args: SimulateArgs) -> Result<()> {
    let (specs, experiment) = args.controllers.parsed()?;
    let horizon = positive("horizon", args.horizon)?;
    let mut settings = AuditSettings::defaults(&experiment, horizon);
    settings.integrator = args.integrator;
    if let Some(dt) = args.dt {
        settings.dt = positive("dt", dt)?;
        settings.step = StepRule::Given;
    }
    let compute = crate::evaluation::audit::controller::compute_for(&experiment);
    let controllers = load_all(&specs, &experiment, &compute)?;
    let target = AuditPlant::new(experiment, compute);
    let labels = target.plant.labels().clone();
    let starts = match args.state.is_empty() {
        true if args.starts == 0 => {
            return Err(Error::input("--starts 0: expected at least one start"));
        }
        true => target.starts(&Starts::Drawn {
            count: args.starts,
            seed: args.seed,
        })?,
        false => args
            .state
            .iter()
            .map(|text| parse_state(text, &labels.states))
            .collect::<Result<Vec<_>>>()?,
    };
    settings.starts = Starts::Given(starts.clone());
    let (settings, _) = common_step(&target, &controllers, &settings, &starts);
    let input = input(&args.disturbance, &target, &settings)?;
    let mut progress = |_: &str, _: usize, _: f64| {};
    let mut traces = Vec::new();
    for controller in &controllers {
        traces.extend(simulate(
            &target,
            controller,
            &settings,
            &starts,
            &input,
            &mut progress,
        )?);
    }
    let folder = match &args.out {
        Some(out) => out.clone(),
        None => default_folder(&specs, &target.experiment.name, "simulate")?,
    };
    let base = SimulationReport {
        experiment: target.experiment.name.clone(),
        horizon,
        dt: settings.dt,
        integrator: format!("{:?}", settings.integrator).to_lowercase(),
        disturbance: args.disturbance.clone(),
        runs: Vec::new(),
    };
    let (report, files) = write(&folder, base, &labels, &traces)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("the report serialises")
        );
        return Ok(());
    }
    println!(
        "`{}` for {} s at dt = {} s ({}), disturbance {}:",
        report.experiment,
        significant(horizon, 6),
        significant(settings.dt, 6),
        report.integrator,
        report.disturbance
    );
    println!("\n| controller | start | J = int [c - gamma^2 |w|^2] dt |\n|---|---|---|");
    for r in &report.runs {
        let start: Vec<String> = r.start.iter().map(|v| significant(*v, 4)).collect();
        println!(
            "| {} | {} | {} |",
            r.controller,
            start.join(", "),
            significant(r.cost, 6)
        );
    }
    println!("\nwrote {} files in {}", files.len(), folder.display());
    Ok(())
}

/// `--disturbance` as the input of every loop, sampled at the steps of
/// `settings`.
fn input(text: &str, target: &AuditPlant, settings: &AuditSettings) -> Result<Input> {
    let horizon = settings.horizon();
    let times: Vec<f64> = (0..horizon.steps).map(|k| k as f64 * horizon.dt).collect();
    let q = target.plant.dims().q;
    let names: Vec<String> = target
        .plant
        .labels()
        .disturbances(q)
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    match text {
        "zero" => Ok(Input::Zero),
        "trained" => Ok(Input::Trained),
        "worst" => Ok(Input::Worst),
        _ if text.starts_with("formula:") => {
            let formulas = &text["formula:".len()..];
            let parameters = target.experiment.plant.parameters();
            let law = FormulaLaw::compile(formulas, &["t".to_string()], &parameters, &names)
                .map_err(|e| Error::input(format!("--disturbance formula:{formulas}: {e}")))?;
            let t = target.compute.tensor(times.clone(), times.len(), 1);
            let values = crate::foundation::compute::to_vec(law.forward(t));
            Ok(Input::Signal(
                values.chunks(q).map(<[f64]>::to_vec).collect(),
            ))
        }
        _ => {
            let path = std::path::Path::new(text);
            if !path.is_file() {
                return Err(Error::input(format!(
                    "--disturbance `{text}`: expected zero, trained, worst, formula:EXPR (in t) or a CSV file (no such file)"
                )));
            }
            let (columns, rows) = read_table(path)?;
            if columns.len() != q + 1 || columns[0] != "t" {
                return Err(Error::input(format!(
                    "{text}: expected the columns t, then {} ({}), got {}",
                    q,
                    names.join(", "),
                    columns.join(", ")
                )));
            }
            Ok(Input::Signal(
                times.iter().map(|t| interpolate(&rows, *t)).collect(),
            ))
        }
    }
}

/// A CSV file's header and numeric rows, sorted by the first column.
fn read_table(path: &std::path::Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, header) = lines
        .next()
        .ok_or_else(|| Error::input(format!("{}: empty file", path.display())))?;
    let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    let mut rows = lines
        .map(|(i, line)| {
            let row = line
                .split(',')
                .map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
                .collect::<Option<Vec<f64>>>();
            match row {
                Some(row) if row.len() == columns.len() => Ok(row),
                _ => Err(Error::input(format!(
                    "{}: line {}: expected {} finite numbers",
                    path.display(),
                    i + 1,
                    columns.len()
                ))),
            }
        })
        .collect::<Result<Vec<_>>>()?;
    if rows.is_empty() {
        return Err(Error::input(format!("{}: no rows", path.display())));
    }
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok((columns, rows))
}

/// The rows' values (after the time) at `t`, linear between rows, held
/// before the first and after the last.
fn interpolate(rows: &[Vec<f64>], t: f64) -> Vec<f64> {
    let after = rows.partition_point(|r| r[0] <= t);
    match after {
        0 => rows[0][1..].to_vec(),
        k if k == rows.len() => rows[k - 1][1..].to_vec(),
        k => {
            let (a, b) = (&rows[k - 1], &rows[k]);
            let s = (t - a[0]) / (b[0] - a[0]);
            a[1..]
                .iter()
                .zip(&b[1..])
                .map(|(x, y)| x + s * (y - x))
                .collect()
        }
    }
}
