//! `tpi eval`: the trained policy on the double lane change with a road slope
//! (the `full` vehicle model, whatever model it was trained on).

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;
use crate::evaluation::tracking::{self, TrackingSettings, check_slope};
use crate::io;
use crate::trainer::checkpoint;

/// Arguments of `tpi eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A checkpoint folder, or a run folder (its newest checkpoint), of a vehicle run.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Road side slope beta in degrees (w = sin(beta)).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    slope_deg: f64,
    /// Folder for the trajectory CSV (default: the run folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Simulate, print the metrics, write the CSV.
pub fn run(args: EvalArgs) -> Result<()> {
    let slope = check_slope(args.slope_deg)?;
    let (experiment, iteration, mut trajectories) = tracking::evaluate(&args.checkpoint, &[slope])?;
    let trajectory = trajectories.pop().expect("one slope, one trajectory");
    let settings = TrackingSettings::default();
    println!(
        "`{}` at iteration {iteration}, slope {} deg, full model, RK4, dt {} s, {} s:",
        experiment.name, args.slope_deg, settings.dt, settings.duration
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
    let folder = match args.out {
        Some(out) => out,
        None => checkpoint::run_folder(&args.checkpoint)?,
    };
    let (path, figure) =
        io::evaluation::write_tracking(&folder, &experiment.name, args.slope_deg, &trajectory)?;
    println!("  trajectory: {} and {}", path.display(), figure.display());
    Ok(())
}
