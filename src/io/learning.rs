//! `learning.png`, a run's learning curves from its `metrics.csv`: for
//! linear policies each gain against the iteration with the exact `theta*`
//! dashed (paper Fig. 2); for networks `mean|H|` and `mean H` (paper Fig. 3).

use std::path::{Path, PathBuf};

use plotters::style::{BLACK, BLUE, GREEN, MAGENTA, RED, RGBColor};

use super::figures::{self, Line, Panel};
use crate::evaluation::{row_major, solve_gare};
use crate::experiment::Experiment;
use crate::foundation::error::{Error, Result};

const COLORS: [RGBColor; 5] = [BLUE, RED, GREEN, MAGENTA, BLACK];

/// A run's `metrics.csv`: its column names and rows (an empty cell: NaN).
pub(crate) struct Metrics {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Metrics {
    pub fn read(run: &Path) -> Result<Self> {
        let path = run.join("metrics.csv");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| Error::input(format!("{}: {e}", path.display())))?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows: Vec<Vec<f64>> = lines
            .map(|l| {
                l.split(',')
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        if rows.is_empty() {
            return Err(Error::input(format!(
                "{}: no iterations recorded",
                path.display()
            )));
        }
        Ok(Self { header, rows })
    }

    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// `(iteration, value)` of column `i`.
    fn series(&self, i: usize) -> Vec<(f64, f64)> {
        self.rows
            .iter()
            .map(|r| (r[0], r.get(i).copied().unwrap_or(f64::NAN)))
            .collect()
    }
}

/// Draw `learning.png` in a run folder from its metrics.
pub fn learning_curves(run: &Path) -> Result<PathBuf> {
    let metrics = Metrics::read(run)?;
    let experiment = Experiment::load(&run.join("experiment.toml").display().to_string())?;
    let out = run.join("learning.png");
    let thetas: Vec<(usize, &str)> = metrics
        .header
        .iter()
        .enumerate()
        .filter(|(_, h)| h.starts_with("theta_"))
        .map(|(i, h)| (i, h.as_str()))
        .collect();
    match (thetas.is_empty(), experiment.plant.as_linear()) {
        (false, Some(plant)) => {
            // A run trained with --no-check may have no exact answer to draw.
            let star = solve_gare(&plant).ok().map(|s| row_major(&s.theta_star));
            gains(&out, &experiment.name, &metrics, &thetas, star.as_deref())?;
        }
        _ => losses(&out, &experiment.name, &metrics)?,
    }
    Ok(out)
}

/// Each gain against the iteration, its exact value dashed where known.
fn gains(
    out: &Path,
    name: &str,
    metrics: &Metrics,
    thetas: &[(usize, &str)],
    star: Option<&[f64]>,
) -> Result<()> {
    let last = metrics.rows.last().map_or(0.0, |r| r[0]);
    // Each exact gain named after its trained one, so the legend maps to the lines.
    let star_labels: Vec<String> = thetas
        .iter()
        .map(|(_, name)| format!("{name}* (exact)"))
        .collect();
    let mut curves = Vec::new();
    for (k, (i, gain)) in thetas.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        curves.push(Line {
            points: metrics.series(*i),
            color,
            label: gain,
            dashed: false,
        });
        if let Some(star) = star {
            curves.push(Line {
                points: vec![(1.0, star[k]), (last, star[k])],
                color,
                label: &star_labels[k],
                dashed: true,
            });
        }
    }
    figures::panels(
        out,
        &[Panel {
            title: format!("{name}: policy weights theta against the game Riccati answer theta*"),
            x_label: "iteration",
            y_label: "theta",
            lines: curves,
        }],
    )
}

/// `mean|H|` and `mean H` against the iteration, then the diagnostics:
/// the share of agents with `H > 0`, the value network's level and the
/// value check's median `J / V` with its quartiles (docs/design.md,
/// "What a run shows: diagnostics and the value check"), where the metrics have them.
fn losses(out: &Path, name: &str, metrics: &Metrics) -> Result<()> {
    let (abs, mean) = (
        metrics.column("mean_abs_h").unwrap_or(1),
        metrics.column("mean_h").unwrap_or(2),
    );
    let line = |i: usize, color, label| Line {
        points: metrics.series(i),
        color,
        label,
        dashed: false,
    };
    let panel = |title: String, y_label, lines| Panel {
        title,
        x_label: "iteration",
        y_label,
        lines,
    };
    // On a log axis (the loss spans decades), with the verdict's blocks and
    // the rise it flags: a block above twice the lowest before it, after the
    // first fifth, crosses the dashed line.
    let log = |points: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        points
            .into_iter()
            .filter(|(_, v)| *v > 0.0 && v.is_finite())
            .map(|(k, v)| (k, v.log10()))
            .collect()
    };
    let series = metrics.series(abs);
    let block = (series.len() / 20).max(1);
    let (mut blocks, mut limit) = (Vec::new(), Vec::new());
    let mut lowest = f64::INFINITY;
    for (k, chunk) in series.chunks(block).enumerate() {
        let mean = chunk.iter().map(|(_, v)| v).sum::<f64>() / chunk.len() as f64;
        let (from, to) = (chunk[0].0, chunk[chunk.len() - 1].0);
        blocks.extend([(from, mean), (to, mean)]);
        if k >= (series.len().div_ceil(block) / 5).max(1) && lowest.is_finite() {
            limit.extend([(from, 2.0 * lowest), (to, 2.0 * lowest)]);
        }
        lowest = lowest.min(mean);
    }
    let mut panels = vec![
        panel(
            format!("{name}: value loss mean|H| (log10)"),
            "log10 mean |H|",
            vec![
                Line {
                    points: log(series),
                    color: BLUE,
                    label: "mean|H|",
                    dashed: false,
                },
                Line {
                    points: log(blocks),
                    color: BLACK,
                    label: "block means (a twentieth of the run)",
                    dashed: false,
                },
                Line {
                    points: log(limit),
                    color: RED,
                    label: "twice the lowest block before: a rise above it is flagged",
                    dashed: true,
                },
            ],
        ),
        panel(
            "policy loss mean H".into(),
            "mean H",
            vec![line(mean, RED, "mean H")],
        ),
    ];
    let mut diagnostics = Vec::new();
    if let Some(i) = metrics.column("positive_h_share") {
        diagnostics.push(line(i, BLUE, "share of agents with H > 0"));
    }
    if let Some(i) = metrics.column("prior_share")
        && metrics.rows.iter().any(|r| r[i].is_finite())
    {
        diagnostics.push(line(i, GREEN, "prior's share of V (sum c q / sum V)"));
    }
    if let Some(i) = metrics.column("floor_share")
        && metrics
            .rows
            .iter()
            .any(|r| r.get(i).is_some_and(|v| v.is_finite()))
    {
        diagnostics.push(line(i, BLACK, "share of agents at the form's floor"));
    }
    if !diagnostics.is_empty() {
        panels.push(panel(
            "H's sign and the value's level".into(),
            "share",
            diagnostics,
        ));
    }
    if let Some(i) = metrics.column("check_median_ratio") {
        let checked = |i: usize| -> Vec<(f64, f64)> {
            metrics
                .series(i)
                .into_iter()
                .filter(|(_, v)| v.is_finite())
                .collect()
        };
        if !checked(i).is_empty() {
            let quartile = |k: usize, label| Line {
                points: checked(i + k),
                color: BLACK,
                label,
                dashed: true,
            };
            panels.push(panel(
                "value check: cost paid over V at the start".into(),
                "J / V",
                vec![
                    Line {
                        points: checked(i),
                        color: MAGENTA,
                        label: "median J / V",
                        dashed: false,
                    },
                    quartile(1, "lower quartile"),
                    quartile(2, "upper quartile"),
                ],
            ));
        }
    }
    figures::panels(out, &panels)
}
