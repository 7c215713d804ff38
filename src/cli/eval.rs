//! `tpi eval`: the trained policy on the double lane change with a road slope
//! (the `full` vehicle model, whatever model it was trained on).

use std::io::Write;
use std::path::PathBuf;

use clap::Args;

use crate::compute::{BackendKind, Compute};
use crate::error::{Error, Result};
use crate::evaluation::tracking::{self, TrackingSettings, Trajectory};
use crate::experiment::Experiment;
use crate::io::{checkpoint, figures, write_atomic};
use crate::plant::{self, Plant};
use crate::plant::{PlantConfig, VehicleModel};
use crate::trainer::networks::{self, Loaded, Weights};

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

/// Largest slope accepted, in degrees: `w = sin(beta)` must stay a side slope.
pub const MAX_SLOPE_DEG: f64 = 45.0;

/// Check a slope in degrees.
pub fn check_slope(degrees: f64) -> Result<f64> {
    if degrees.is_finite() && degrees.abs() <= MAX_SLOPE_DEG {
        Ok(degrees.to_radians())
    } else {
        Err(Error::input(format!(
            "slope {degrees} deg: expected a side slope within +-{MAX_SLOPE_DEG} deg"
        )))
    }
}

/// The full vehicle model of a checkpoint's experiment, and its trained networks.
pub fn load_vehicle(path: &std::path::Path) -> Result<(Experiment, Box<dyn Plant>, Loaded)> {
    let folder = checkpoint::resolve(path)?;
    let state = checkpoint::read_state(&folder)?;
    let mut experiment = state.experiment.clone();
    let PlantConfig::Vehicle(vehicle) = &mut experiment.plant else {
        return Err(Error::input(format!(
            "{}: the tracking evaluation needs a vehicle experiment, this checkpoint is of `{}`",
            folder.display(),
            state.experiment.name
        )));
    };
    vehicle.model = VehicleModel::Full;
    let compute = Compute::new(BackendKind::default(), experiment.precision);
    let plant = plant::build(&experiment.plant, &compute);
    let loaded = networks::load_checkpoint(&folder, Weights::Last)?;
    Ok((experiment, plant, loaded))
}

/// Simulate, print the metrics, write the CSV.
pub fn run(args: EvalArgs) -> Result<()> {
    let slope = check_slope(args.slope_deg)?;
    let (experiment, plant, loaded) = load_vehicle(&args.checkpoint)?;
    let compute = Compute::new(BackendKind::default(), experiment.precision);
    let settings = TrackingSettings::default();
    let policy = burn::module::Module::valid(&loaded.networks.policy);
    let trajectory = tracking::simulate(plant.as_ref(), &policy, &[slope], settings, &compute)
        .pop()
        .expect("one slope, one trajectory");
    println!(
        "`{}` at iteration {}, slope {} deg, full model, RK4, dt {} s, {} s:",
        experiment.name, loaded.state.iteration, args.slope_deg, settings.dt, settings.duration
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
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    let path = folder.join(format!("eval-slope-{}deg.csv", args.slope_deg));
    write_atomic(&path, &csv(&trajectory))?;
    let figure = path.with_extension("png");
    let title = format!("{} at {} deg slope", experiment.name, args.slope_deg);
    figures::tracking(&figure, &trajectory, &title)?;
    println!("  trajectory: {} and {}", path.display(), figure.display());
    Ok(())
}

/// The trajectory as CSV: time, position, heading, references, errors, controls.
fn csv(t: &Trajectory) -> Vec<u8> {
    let mut out = Vec::new();
    writeln!(
        out,
        "time_s,x_m,y_m,psi_rad,y_ref_m,phi_ref_rad,e_y_m,e_phi_rad,delta_rad,a_x_m_s2"
    )
    .expect("in memory");
    for i in 0..t.time.len() {
        let [delta, a_x] = t.controls[i];
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{}",
            t.time[i],
            t.x[i],
            t.y[i],
            t.psi[i],
            t.y_ref[i],
            t.phi_ref[i],
            t.y[i] - t.y_ref[i],
            t.psi[i] - t.phi_ref[i],
            delta,
            a_x
        )
        .expect("in memory");
    }
    out
}
