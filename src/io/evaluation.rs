//! The tracking evaluation's files: a trajectory's CSV and figure (paper
//! Fig. 4), and a robustness sweep's `robustness.md` (the table),
//! `robustness.csv` and `robustness.png` (paper Fig. 5).

use std::path::{Path, PathBuf};

use plotters::style::{BLUE, CYAN, GREEN, MAGENTA, RED};

use super::figures::{self, Line, Panel};
use super::write_atomic;
use crate::error::{Error, Result};
use crate::evaluation::robustness::Sweep;
use crate::evaluation::tracking::{self, Trajectory};

/// Write a trajectory at `slope_deg` as `eval-slope-<slope>deg.csv` and
/// `.png` into `folder` (made if missing); the two paths.
pub fn write_tracking(
    folder: &Path,
    name: &str,
    slope_deg: f64,
    trajectory: &Trajectory,
) -> Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let path = folder.join(format!("eval-slope-{slope_deg}deg.csv"));
    write_atomic(&path, &tracking::csv(trajectory))?;
    let figure = path.with_extension("png");
    figures::tracking(
        &figure,
        trajectory,
        &format!("{name} at {slope_deg} deg slope"),
    )?;
    Ok((path, figure))
}

/// Write the sweep's table, CSV and figure into `folder` (made if missing).
pub fn write_sweep(folder: &Path, sweep: &Sweep) -> Result<()> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    write_atomic(&folder.join("robustness.csv"), sweep.csv().as_bytes())?;
    write_atomic(&folder.join("robustness.md"), sweep.table().as_bytes())?;
    let [[tpi_phi, tpi_y], [dgpi_phi, dgpi_y]] = sweep.metrics();
    let others: Vec<[Vec<f64>; 2]> = sweep
        .others
        .iter()
        .map(|(_, runs)| {
            [
                runs.iter().map(|t| t.i_phi_degrees()).collect(),
                runs.iter().map(|t| t.i_y()).collect(),
            ]
        })
        .collect();
    let colors = [GREEN, MAGENTA, CYAN];
    let line = |values: &[f64], label, color, dashed| Line {
        points: sweep
            .slopes_deg
            .iter()
            .copied()
            .zip(values.iter().copied())
            .collect(),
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
                lines: [
                    line(&tpi_phi, "TPI", BLUE, false),
                    line(&dgpi_phi, "DGPI", RED, true),
                ]
                .into_iter()
                .chain(
                    others
                        .iter()
                        .zip(&sweep.others)
                        .enumerate()
                        .map(|(i, ([phi, _], (label, _)))| line(phi, label, colors[i % 3], false)),
                )
                .collect(),
            },
            Panel {
                title: "lateral precision I_y against the road slope".into(),
                x_label: "slope beta [deg]",
                y_label: "I_y [m]",
                lines: [
                    line(&tpi_y, "TPI", BLUE, false),
                    line(&dgpi_y, "DGPI", RED, true),
                ]
                .into_iter()
                .chain(
                    others
                        .iter()
                        .zip(&sweep.others)
                        .enumerate()
                        .map(|(i, ([_, y], (label, _)))| line(y, label, colors[i % 3], false)),
                )
                .collect(),
            },
        ],
    )
}
