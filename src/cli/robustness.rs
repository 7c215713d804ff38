//! `tpi robustness`: the tracking evaluation of a TPI and a DGPI policy at
//! every slope of a range (paper Fig. 5), as a table, a CSV and a figure.

use std::path::PathBuf;

use clap::Args;

use crate::evaluation::robustness;
use crate::foundation::error::Result;
use crate::io;
use crate::io::controller::{ControllerSpec, load_for_tracking, vehicle_run};
use crate::trainer::checkpoint;

/// Arguments of `tpi robustness`.
#[derive(Debug, Args)]
pub struct RobustnessArgs {
    /// Checkpoint (or run folder) of the TPI policy.
    #[arg(long)]
    tpi: PathBuf,
    /// Checkpoint (or run folder) of the DGPI policy.
    #[arg(long)]
    dgpi: PathBuf,
    /// Slopes in degrees as `first:last:step`.
    #[arg(long, default_value = "-10:10:1", allow_hyphen_values = true)]
    slopes_deg: String,
    /// Also drive another controller (repeatable): `riccati`, `formula:EXPR;EXPR` or an
    /// export file, on the TPI run's vehicle.
    #[arg(long = "controller", short, allow_hyphen_values = true)]
    controllers: Vec<String>,
    /// Step (s) of every run (RK4 and the control's sample and hold),
    /// checked at half of it. Default: each controller's faithful step, as
    /// `tpi eval` picks it.
    #[arg(long)]
    dt: Option<f64>,
    /// Folder for robustness.csv and robustness.png (default: the TPI run folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Run the sweep and write its outputs.
pub fn run(args: RobustnessArgs) -> Result<()> {
    let slopes = robustness::parse_range(&args.slopes_deg, "--slopes-deg")?;
    eprintln!("simulating {} slopes for each policy ...", slopes.len());
    let specs = args
        .controllers
        .iter()
        .map(|c| ControllerSpec::parse(c))
        .collect::<Result<Vec<_>>>()?;
    let (tpi, _, tpi_law) = vehicle_run(&args.tpi)?;
    let (dgpi, _, dgpi_law) = vehicle_run(&args.dgpi)?;
    let controllers = specs
        .iter()
        .map(|spec| load_for_tracking(spec, &tpi))
        .collect::<Result<Vec<_>>>()?;
    let sweep = robustness::sweep((&tpi, &tpi_law), (&dgpi, &dgpi_law), &slopes, args.dt)?
        .with_controllers(&tpi, &controllers)?;
    println!("{}", sweep.table());
    let folder = match args.out {
        Some(out) => out,
        None => checkpoint::run_folder(&args.tpi)?,
    };
    io::tracking::write_sweep(&folder, &sweep)?;
    println!(
        "wrote robustness.md, robustness.csv and robustness.png in {}",
        folder.display()
    );
    Ok(())
}
