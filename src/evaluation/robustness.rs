//! The robustness sweep (paper Fig. 5): the tracking evaluation of a TPI and
//! a DGPI policy at every slope of a range, the ranges (max - min over the
//! slopes) of their precision metrics, and their spread over seeds.

use std::fmt::Write as _;

use super::audit::Controller;
use super::tracking::{self, Trajectory, check_slope};
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::Law;

/// The paper's ranges (max - min over -10..10 deg): I_phi (deg) and I_y (m), TPI then DGPI.
pub const PAPER_RANGES: [[f64; 2]; 2] = [[0.24, 1.20], [0.004, 0.233]];

/// Both policies' trajectories at every slope.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Slopes in degrees.
    pub slopes_deg: Vec<f64>,
    /// The step every controller is driven at (`None`: each its faithful one).
    pub dt: Option<f64>,
    /// TPI's trajectory per slope.
    pub tpi: Vec<Trajectory>,
    /// DGPI's trajectory per slope.
    pub dgpi: Vec<Trajectory>,
    /// Other controllers (`--controller riccati`, ...): label and trajectory per slope.
    pub others: Vec<(String, Vec<Trajectory>)>,
}

/// A sweep's ranges of TPI's and DGPI's `I_phi` (deg) and `I_y` (m), their
/// worst values (a range says nothing of a controller that fails at every
/// slope), and whether any run stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranges {
    /// TPI's `[I_phi, I_y]` ranges.
    pub tpi: [f64; 2],
    /// DGPI's `[I_phi, I_y]` ranges.
    pub dgpi: [f64; 2],
    /// The largest `[I_phi, I_y]`, TPI's then DGPI's.
    pub worst: [[f64; 2]; 2],
    /// Whether a run left the model's range before the end.
    pub stopped: bool,
}

/// A vehicle run's controller: its experiment and law.
pub type Run<'a> = (&'a Experiment, &'a Law);

/// The tracking evaluation of the TPI and the DGPI run's controllers at
/// `slopes_deg`, at the step `dt` or each controller's faithful one.
pub fn sweep(tpi: Run, dgpi: Run, slopes_deg: &[f64], dt: Option<f64>) -> Result<Sweep> {
    let radians: Vec<f64> = slopes_deg.iter().map(|s| s.to_radians()).collect();
    Ok(Sweep {
        slopes_deg: slopes_deg.to_vec(),
        dt,
        tpi: tracking::evaluate(tpi.1, tpi.0, &radians, dt)?.0,
        dgpi: tracking::evaluate(dgpi.1, dgpi.0, &radians, dt)?.0,
        others: Vec::new(),
    })
}

impl Sweep {
    /// The same sweep with `controllers` driven too, on the vehicle
    /// `experiment` (the TPI run's).
    pub fn with_controllers(
        mut self,
        experiment: &Experiment,
        controllers: &[Controller],
    ) -> Result<Self> {
        let radians: Vec<f64> = self.slopes_deg.iter().map(|s| s.to_radians()).collect();
        for c in controllers {
            let (runs, _) = tracking::evaluate(&c.law, experiment, &radians, self.dt)?;
            self.others.push((c.label.clone(), runs));
        }
        Ok(self)
    }
}

fn range(values: &[f64]) -> f64 {
    max(values) - values.iter().copied().fold(f64::INFINITY, f64::min)
}

fn max(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// `[I_phi (deg), I_y (m)]` of each trajectory.
fn metrics(runs: &[Trajectory]) -> [Vec<f64>; 2] {
    [
        runs.iter().map(Trajectory::i_phi_degrees).collect(),
        runs.iter().map(Trajectory::i_y).collect(),
    ]
}

impl Sweep {
    /// TPI's then DGPI's `[I_phi, I_y]` per slope.
    pub fn metrics(&self) -> [[Vec<f64>; 2]; 2] {
        [metrics(&self.tpi), metrics(&self.dgpi)]
    }

    /// The other controllers' `[I_phi, I_y]` per slope, in order.
    pub fn other_metrics(&self) -> Vec<[Vec<f64>; 2]> {
        self.others.iter().map(|(_, runs)| metrics(runs)).collect()
    }

    /// The ranges and worst values.
    pub fn ranges(&self) -> Ranges {
        let [[tpi_phi, tpi_y], [dgpi_phi, dgpi_y]] = self.metrics();
        Ranges {
            tpi: [range(&tpi_phi), range(&tpi_y)],
            dgpi: [range(&dgpi_phi), range(&dgpi_y)],
            worst: [[max(&tpi_phi), max(&tpi_y)], [max(&dgpi_phi), max(&dgpi_y)]],
            stopped: self
                .tpi
                .iter()
                .chain(&self.dgpi)
                .any(|t| t.stopped_at.is_some()),
        }
    }

    /// The per-slope table and the ranges beside the paper's, as markdown.
    pub fn table(&self) -> String {
        let [[tpi_phi, tpi_y], [dgpi_phi, dgpi_y]] = self.metrics();
        let mut table = String::from(
            "| slope [deg] | TPI I_phi [deg] | TPI I_y [m] | DGPI I_phi [deg] | DGPI I_y [m] |\n|---|---|---|---|---|\n",
        );
        let stopped = |t: &Trajectory| {
            t.stopped_at
                .map_or(String::new(), |s| format!(" (stopped {s:.1} s)"))
        };
        for (i, slope) in self.slopes_deg.iter().enumerate() {
            let _ = writeln!(
                table,
                "| {slope} | {:.4}{} | {:.4} | {:.4}{} | {:.4} |",
                tpi_phi[i],
                stopped(&self.tpi[i]),
                tpi_y[i],
                dgpi_phi[i],
                stopped(&self.dgpi[i]),
                dgpi_y[i]
            );
        }
        let r = self.ranges();
        let _ = write!(
            table,
            "\n| range (max - min) | TPI | DGPI | paper TPI | paper DGPI |\n|---|---|---|---|---|\n| I_phi [deg] | {:.4} | {:.4} | {} | {} |\n| I_y [m] | {:.4} | {:.4} | {} | {} |\n",
            r.tpi[0],
            r.dgpi[0],
            PAPER_RANGES[0][0],
            PAPER_RANGES[0][1],
            r.tpi[1],
            r.dgpi[1],
            PAPER_RANGES[1][0],
            PAPER_RANGES[1][1]
        );
        for (label, runs) in &self.others {
            let [phi, y] = metrics(runs);
            let _ = write!(
                table,
                "\n| {label}: slope [deg] | I_phi [deg] | I_y [m] |\n|---|---|---|\n"
            );
            for (i, slope) in self.slopes_deg.iter().enumerate() {
                let _ = writeln!(
                    table,
                    "| {slope} | {:.4}{} | {:.4} |",
                    phi[i],
                    stopped(&runs[i]),
                    y[i]
                );
            }
            let _ = writeln!(
                table,
                "| range (max - min) | {:.4} | {:.4} |",
                range(&phi),
                range(&y)
            );
        }
        if r.stopped {
            table.push_str(&format!(
                "\nRuns marked \"stopped\" left the model's range (v_x below {} m/s); their metrics cover the part before.\n",
                tracking::MIN_SPEED
            ));
        }
        table
    }

    /// The per-slope metrics and stop times as CSV.
    pub fn csv(&self) -> String {
        let [[tpi_phi, tpi_y], [dgpi_phi, dgpi_y]] = self.metrics();
        let mut csv = String::from(
            "slope_deg,tpi_i_phi_deg,tpi_i_y_m,dgpi_i_phi_deg,dgpi_i_y_m,tpi_stopped_s,dgpi_stopped_s",
        );
        let others = self.other_metrics();
        for (label, _) in &self.others {
            let name = label.replace(|c: char| !c.is_ascii_alphanumeric(), "_");
            let _ = write!(csv, ",{name}_i_phi_deg,{name}_i_y_m");
        }
        csv.push('\n');
        let at = |t: &Trajectory| t.stopped_at.map_or(String::new(), |s| s.to_string());
        for (i, slope) in self.slopes_deg.iter().enumerate() {
            let _ = write!(
                csv,
                "{slope},{},{},{},{},{},{}",
                tpi_phi[i],
                tpi_y[i],
                dgpi_phi[i],
                dgpi_y[i],
                at(&self.tpi[i]),
                at(&self.dgpi[i])
            );
            for [phi, y] in &others {
                let _ = write!(csv, ",{},{}", phi[i], y[i]);
            }
            csv.push('\n');
        }
        csv
    }
}

/// `mean +- sample standard deviation`.
fn spread(values: &[f64]) -> String {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0).max(1.0);
    format!("{mean:.4} +- {:.4}", var.sqrt())
}

/// The per-seed ranges, their mean and spread, and the paper's, as markdown.
pub fn seeds_table(seeds: &[u64], ranges: &[Ranges]) -> String {
    let [paper_phi, paper_y] = PAPER_RANGES;
    let mut report = String::from(
        "## Robustness ranges per seed (max - min over the sweep)\n\n\
         | seed | TPI I_phi [deg] | DGPI I_phi [deg] | TPI I_y [m] | DGPI I_y [m] | TPI below DGPI (I_phi, I_y) | worst I_phi, I_y: TPI; DGPI |\n|---|---|---|---|---|---|---|\n",
    );
    let yes = |below: bool| if below { "yes" } else { "no" };
    for (seed, r) in seeds.iter().zip(ranges) {
        let _ = writeln!(
            report,
            "| [{seed}](seed{seed}/report.md) | {:.4} | {:.4} | {:.4} | {:.4} | {}, {}{} | {:.2} deg, {:.3} m; {:.2} deg, {:.3} m |",
            r.tpi[0],
            r.dgpi[0],
            r.tpi[1],
            r.dgpi[1],
            yes(r.tpi[0] < r.dgpi[0]),
            yes(r.tpi[1] < r.dgpi[1]),
            if r.stopped {
                " (a run stopped early)"
            } else {
                ""
            },
            r.worst[0][0],
            r.worst[0][1],
            r.worst[1][0],
            r.worst[1][1],
        );
    }
    let of = |f: fn(&Ranges) -> f64| spread(&ranges.iter().map(f).collect::<Vec<_>>());
    let _ = writeln!(
        report,
        "| mean +- std | {} | {} | {} | {} | | |\n| paper | {} | {} | {} | {} | | |",
        of(|r| r.tpi[0]),
        of(|r| r.dgpi[0]),
        of(|r| r.tpi[1]),
        of(|r| r.dgpi[1]),
        paper_phi[0],
        paper_phi[1],
        paper_y[0],
        paper_y[1],
    );
    report
}

/// Parse `first:last:step` into the slopes it lists (last included);
/// `label` names the argument in errors.
pub fn parse_range(text: &str, label: &str) -> Result<Vec<f64>> {
    let bad = |why: &str| {
        Error::input(format!(
            "{label} `{text}`: {why} (expected first:last:step, e.g. -10:10:1)"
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
