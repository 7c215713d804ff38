//! The tracking evaluation's files: a trajectory's CSV and figure (paper
//! Fig. 4), and a robustness sweep's `robustness.md` (the table),
//! `robustness.csv` and `robustness.png` (paper Fig. 5).

use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::style::{BLUE, CYAN, GREEN, MAGENTA, RED};

use super::figures::{self, Line, Panel};
use super::write_atomic;
use crate::evaluation::robustness::Sweep;
use crate::evaluation::tracking::Trajectory;
use crate::foundation::error::{Error, Result};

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
    write_atomic(&path, &csv(trajectory))?;
    let figure = path.with_extension("png");
    figures::tracking(
        &figure,
        trajectory,
        &format!("{name} at {slope_deg} deg slope"),
    )?;
    Ok((path, figure))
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

/// Write the sweep's table, CSV and figure into `folder` (made if missing).
pub fn write_sweep(folder: &Path, sweep: &Sweep) -> Result<()> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    write_atomic(&folder.join("robustness.csv"), sweep.csv().as_bytes())?;
    write_atomic(&folder.join("robustness.md"), sweep.table().as_bytes())?;
    let [tpi, dgpi] = sweep.metrics();
    let others = sweep.other_metrics();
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
    // Metric `m` (0: I_phi, 1: I_y) of every controller.
    let lines = |m: usize| -> Vec<Line> {
        let mut lines = vec![
            line(&tpi[m], "TPI", BLUE, false),
            line(&dgpi[m], "DGPI", RED, true),
        ];
        lines.extend(
            others
                .iter()
                .zip(&sweep.others)
                .enumerate()
                .map(|(i, (metric, (label, _)))| line(&metric[m], label, colors[i % 3], false)),
        );
        lines
    };
    figures::panels(
        &folder.join("robustness.png"),
        &[
            Panel {
                title: "yaw angle precision I_phi against the road slope".into(),
                x_label: "slope beta [deg]",
                y_label: "I_phi [deg]",
                lines: lines(0),
            },
            Panel {
                title: "lateral precision I_y against the road slope".into(),
                x_label: "slope beta [deg]",
                y_label: "I_y [m]",
                lines: lines(1),
            },
        ],
    )
}
