//! `tpi robustness`: the tracking evaluation of a TPI and a DGPI policy at
//! every slope of a range (paper Fig. 5), as a table, a CSV and a figure.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use plotters::style::{BLUE, RED};

use super::eval::{check_slope, load_vehicle};
use crate::compute::{BackendKind, Compute};
use crate::error::{Error, Result};
use crate::evaluation::tracking::{self, TrackingSettings, Trajectory};
use crate::io::figures::{self, Line, Panel};
use crate::io::{checkpoint, write_atomic};

/// The paper's ranges (max - min over -10..10 deg): I_phi (deg) and I_y (m), TPI then DGPI.
pub const PAPER_RANGES: [[f64; 2]; 2] = [[0.24, 1.20], [0.004, 0.233]];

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

fn range(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - values.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Run the sweep and write its outputs.
pub fn run(args: RobustnessArgs) -> Result<()> {
    let slopes = parse_range(&args.slopes_deg)?;
    let radians: Vec<f64> = slopes.iter().map(|s| s.to_radians()).collect();
    let settings = TrackingSettings::default();
    let sweep = |path: &PathBuf| -> Result<Vec<Trajectory>> {
        let (experiment, plant, loaded) = load_vehicle(path)?;
        let compute = Compute::new(BackendKind::default(), experiment.precision);
        let policy = burn::module::Module::valid(&loaded.networks.policy);
        Ok(tracking::simulate(
            plant.as_ref(),
            &policy,
            &radians,
            settings,
            &compute,
        ))
    };
    eprintln!("simulating {} slopes for each policy ...", slopes.len());
    let (tpi, dgpi) = (sweep(&args.tpi)?, sweep(&args.dgpi)?);
    let metric =
        |runs: &[Trajectory], f: fn(&Trajectory) -> f64| runs.iter().map(f).collect::<Vec<_>>();
    let (tpi_phi, tpi_y) = (
        metric(&tpi, Trajectory::i_phi_degrees),
        metric(&tpi, Trajectory::i_y),
    );
    let (dgpi_phi, dgpi_y) = (
        metric(&dgpi, Trajectory::i_phi_degrees),
        metric(&dgpi, Trajectory::i_y),
    );

    let mut table = String::from(
        "| slope [deg] | TPI I_phi [deg] | TPI I_y [m] | DGPI I_phi [deg] | DGPI I_y [m] |\n|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "slope_deg,tpi_i_phi_deg,tpi_i_y_m,dgpi_i_phi_deg,dgpi_i_y_m,tpi_stopped_s,dgpi_stopped_s\n",
    );
    let stopped = |t: &Trajectory| {
        t.stopped_at
            .map_or(String::new(), |s| format!(" (stopped {s:.1} s)"))
    };
    for i in 0..slopes.len() {
        let _ = writeln!(
            table,
            "| {} | {:.4}{} | {:.4} | {:.4}{} | {:.4} |",
            slopes[i],
            tpi_phi[i],
            stopped(&tpi[i]),
            tpi_y[i],
            dgpi_phi[i],
            stopped(&dgpi[i]),
            dgpi_y[i]
        );
        let at = |t: &Trajectory| t.stopped_at.map_or(String::new(), |s| s.to_string());
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{}",
            slopes[i],
            tpi_phi[i],
            tpi_y[i],
            dgpi_phi[i],
            dgpi_y[i],
            at(&tpi[i]),
            at(&dgpi[i])
        );
    }
    let _ = write!(
        table,
        "\n| range (max - min) | TPI | DGPI | paper TPI | paper DGPI |\n|---|---|---|---|---|\n| I_phi [deg] | {:.4} | {:.4} | {} | {} |\n| I_y [m] | {:.4} | {:.4} | {} | {} |\n",
        range(&tpi_phi),
        range(&dgpi_phi),
        PAPER_RANGES[0][0],
        PAPER_RANGES[0][1],
        range(&tpi_y),
        range(&dgpi_y),
        PAPER_RANGES[1][0],
        PAPER_RANGES[1][1]
    );
    if tpi.iter().chain(&dgpi).any(|t| t.stopped_at.is_some()) {
        table.push_str(&format!(
            "\nRuns marked \"stopped\" left the model's range (v_x below {} m/s); their metrics cover the part before.\n",
            tracking::MIN_SPEED
        ));
    }
    println!("{table}");

    let folder = match args.out {
        Some(out) => out,
        None => checkpoint::run_folder(&args.tpi)?,
    };
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    write_atomic(&folder.join("robustness.csv"), csv.as_bytes())?;
    write_atomic(&folder.join("robustness.md"), table.as_bytes())?;
    let line = |values: &[f64], label, color, dashed| Line {
        points: slopes.iter().copied().zip(values.iter().copied()).collect(),
        color,
        label,
        dashed,
    };
    figures::panels(
        &folder.join("robustness.png"),
        &[
            Panel {
                title: "yaw angle precision I_phi against the road slope".into(),
                x_label: "slope beta [deg]",
                y_label: "I_phi [deg]",
                lines: vec![
                    line(&tpi_phi, "TPI", BLUE, false),
                    line(&dgpi_phi, "DGPI", RED, true),
                ],
            },
            Panel {
                title: "lateral precision I_y against the road slope".into(),
                x_label: "slope beta [deg]",
                y_label: "I_y [m]",
                lines: vec![
                    line(&tpi_y, "TPI", BLUE, false),
                    line(&dgpi_y, "DGPI", RED, true),
                ],
            },
        ],
    )?;
    println!(
        "wrote robustness.md, robustness.csv and robustness.png in {}",
        folder.display()
    );
    Ok(())
}
