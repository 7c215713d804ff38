//! `tpi eval`: a controller on the double lane change with a road slope (the
//! `full` vehicle model, whatever model it was trained on): a trained
//! policy, or `--controller riccati` / `formula:...` / an export.

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::evaluation::tracking::{self, TrackingSettings, Trajectory, check_slope};
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};
use crate::io;
use crate::io::controller::{ControllerSpec, load_for_tracking, trained_label, vehicle_run};
use crate::iteration::closed_loop::StepCheck;
use crate::trainer::checkpoint;

/// Arguments of `tpi eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A checkpoint folder, or a run folder (its newest checkpoint), of a vehicle run.
    #[arg(long, required_unless_present = "controller")]
    checkpoint: Option<PathBuf>,
    /// Another controller instead: `riccati` (the linearisation's game controller,
    /// saturated as the policy would be), `formula:EXPR;EXPR`, or an export file; the
    /// plant is --experiment's, or --checkpoint's.
    #[arg(long, short, allow_hyphen_values = true)]
    controller: Option<String>,
    /// The vehicle experiment of --controller (default: --checkpoint's).
    #[arg(long, short)]
    experiment: Option<String>,
    /// Road side slope beta in degrees (w = sin(beta)).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    slope_deg: f64,
    /// Step (s) of the RK4 integration and of the control's sample and hold. Default:
    /// the step faithful to the continuous loop (the sample and hold's stability
    /// region for the loop linearised at x_e, at most the paper's 0.01 s, halved while
    /// I_phi or I_y move by more than 1% at half of it). The run is repeated at half
    /// the step either way, and a note says where that moves them by more than 1%.
    #[arg(long)]
    dt: Option<f64>,
    /// Folder for the trajectory CSV (default: the run folder, or
    /// `checkpoints/eval-<experiment>-<controller>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object (the metrics and the files written).
    #[arg(long)]
    json: bool,
}

/// Simulate, print the metrics, write the CSV.
pub fn run(args: EvalArgs) -> Result<()> {
    let slope = check_slope(args.slope_deg)?;
    if let Some(dt) = args.dt
        && !(dt.is_finite() && dt > 0.0 && dt <= 1.0)
    {
        return Err(Error::input(format!(
            "--dt {dt}: expected a step in (0, 1] s"
        )));
    }
    let settings = TrackingSettings::default();
    let (experiment, label, iteration, trajectory, step_check) = simulate(&args, slope)?;
    let folder = match (&args.out, &args.checkpoint, &args.controller) {
        (Some(out), _, _) => out.clone(),
        (None, Some(path), None) => checkpoint::run_folder(path)?,
        (None, _, Some(_)) => PathBuf::from(format!(
            "checkpoints/eval-{}-{}",
            experiment.name,
            label.replace(|c: char| !c.is_ascii_alphanumeric(), "-")
        )),
        (None, None, None) => unreachable!("clap requires one of them"),
    };
    let (path, figure) =
        io::tracking::write_tracking(&folder, &experiment.name, args.slope_deg, &trajectory)?;
    if args.json {
        println!(
            "{}",
            json!({
                "experiment": experiment.name,
                "controller": label,
                "iteration": iteration,
                "slope_deg": args.slope_deg,
                "i_phi_deg": trajectory.i_phi_degrees(),
                "i_y_m": trajectory.i_y(),
                "stopped_at_s": trajectory.stopped_at,
                "duration_s": settings.duration,
                "dt_s": step_check.dt,
                "step_check": {
                    "change": step_check.change(),
                    "note": step_check.note(),
                },
                "csv": path,
                "figure": figure,
            })
        );
        return Ok(());
    }
    let at = iteration.map_or(String::new(), |i| format!(" at iteration {i}"));
    println!(
        "`{}` ({label}){at}, slope {} deg, full model, RK4, dt {} s, {} s:",
        experiment.name, args.slope_deg, step_check.dt, settings.duration
    );
    println!(
        "  I_phi = {:.4} deg   I_y = {:.4} m",
        trajectory.i_phi_degrees(),
        trajectory.i_y()
    );
    if let Some(t) = trajectory.stopped_at {
        println!(
            "  the vehicle left the model's range at t = {t:.2} s (v_x below {} m/s): the metrics cover 0..{t:.2} s",
            tracking::MIN_SPEED
        );
    }
    println!(
        "  step check: at dt / 2 the figures move by {:.2}%",
        100.0 * step_check.change()
    );
    if let Some(note) = step_check.note() {
        println!("  note: {note}");
    }
    println!("  trajectory: {} and {}", path.display(), figure.display());
    Ok(())
}

/// The experiment, the controller's label, the checkpoint's iteration, the
/// run and its step's check.
fn simulate(
    args: &EvalArgs,
    slope: f64,
) -> Result<(Experiment, String, Option<usize>, Trajectory, StepCheck)> {
    let Some(text) = &args.controller else {
        let path = args.checkpoint.as_ref().expect("clap requires one of them");
        let (experiment, iteration, law) = vehicle_run(path)?;
        let (mut runs, check) = tracking::evaluate(&law, &experiment, &[slope], args.dt)?;
        let label = trained_label(&experiment);
        let run = runs.pop().expect("one slope");
        return Ok((experiment, label, Some(iteration), run, check));
    };
    let spec = ControllerSpec::parse(text)?;
    let experiment = match (&args.experiment, &args.checkpoint) {
        (Some(name), _) => Experiment::load(name)?,
        (None, Some(path)) => checkpoint::read_state(&checkpoint::resolve(path)?)?.experiment,
        (None, None) => match spec.experiment()? {
            Some(e) => e,
            None => {
                return Err(Error::input(
                    "--experiment: needed with --controller to know the vehicle (e.g. -e vehicle)",
                ));
            }
        },
    };
    let controller = load_for_tracking(&spec, &experiment)?;
    let (mut runs, check) = tracking::evaluate(&controller.law, &experiment, &[slope], args.dt)?;
    Ok((
        experiment,
        controller.label,
        None,
        runs.pop().expect("one slope"),
        check,
    ))
}
