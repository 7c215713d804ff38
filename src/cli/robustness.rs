//! `tpi robustness`: the tracking evaluation of a TPI and a DGPI policy at
//! every slope of a range (paper Fig. 5), as a table, a CSV and a figure.

use std::path::PathBuf;

use clap::Args;

use crate::error::{Error, Result};
use crate::evaluation::audit::controller::ControllerSpec;
use crate::evaluation::robustness;
use crate::evaluation::tracking::check_slope;
use crate::io;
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
    /// Folder for robustness.csv and robustness.png (default: the TPI run folder).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Parse `first:last:step` into the slopes it lists (last included).
pub fn parse_range(text: &str) -> Result<Vec<f64>> {
    let bad = |why: &str| {
        Error::input(format!(
            "--slopes-deg `{text}`: {why} (expected first:last:step, e.g. -10:10:1)"
        ))
    };
    let parts: Vec<f64> = text
        .split(':')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| bad(&format!("`{p}` is not a number")))
        })
        .collect::<Result<_>>()?;
    let [first, last, step] = parts[..] else {
        return Err(bad("three numbers are needed"));
    };
    if !(first.is_finite() && last.is_finite() && step.is_finite())
        || step == 0.0
        || (last - first) * step < 0.0
    {
        return Err(bad("the step must be non-zero and lead from first to last"));
    }
    let count = ((last - first) / step + 1e-9).floor() as usize + 1;
    if count > 10_000 {
        return Err(bad("more than 10000 slopes"));
    }
    let slopes: Vec<f64> = (0..count).map(|i| first + i as f64 * step).collect();
    for s in &slopes {
        check_slope(*s)?;
    }
    Ok(slopes)
}

/// Run the sweep and write its outputs.
pub fn run(args: RobustnessArgs) -> Result<()> {
    let slopes = parse_range(&args.slopes_deg)?;
    eprintln!("simulating {} slopes for each policy ...", slopes.len());
    let specs = args
        .controllers
        .iter()
        .map(|c| ControllerSpec::parse(c))
        .collect::<Result<Vec<_>>>()?;
    let sweep =
        robustness::sweep(&args.tpi, &args.dgpi, &slopes)?.with_controllers(&args.tpi, &specs)?;
    println!("{}", sweep.table());
    let folder = match args.out {
        Some(out) => out,
        None => checkpoint::run_folder(&args.tpi)?,
    };
    io::evaluation::write_sweep(&folder, &sweep)?;
    println!(
        "wrote robustness.md, robustness.csv and robustness.png in {}",
        folder.display()
    );
    Ok(())
}
