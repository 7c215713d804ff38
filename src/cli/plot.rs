//! `tpi plot`: a run's learning curves as PNG. For linear policies each gain
//! against the iteration with the exact `theta*` dashed (paper Fig. 2); for
//! networks `mean|H|` and `mean H` (paper Fig. 3). Training draws it too.

use std::path::{Path, PathBuf};

use clap::Args;
use plotters::style::{BLACK, BLUE, GREEN, MAGENTA, RED, RGBColor};

use crate::error::{Error, Result};
use crate::evaluation::{row_major, solve_gare};
use crate::experiment::Experiment;
use crate::io::figures::{self, Line, Panel};
use crate::plant::PlantConfig;

/// Arguments of `tpi plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A run folder (with metrics.csv and experiment.toml).
    run: PathBuf,
}

/// Draw and say where.
pub fn run(args: PlotArgs) -> Result<()> {
    let path = learning_curves(&args.run)?;
    println!("wrote {}", path.display());
    Ok(())
}

const COLORS: [RGBColor; 5] = [BLUE, RED, GREEN, MAGENTA, BLACK];

/// Draw `learning.png` in a run folder from its metrics.
pub fn learning_curves(run: &Path) -> Result<PathBuf> {
    let metrics_path = run.join("metrics.csv");
    let text = std::fs::read_to_string(&metrics_path)
        .map_err(|e| Error::input(format!("{}: {e}", metrics_path.display())))?;
    let experiment = Experiment::load(&run.join("experiment.toml").display().to_string())?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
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
            metrics_path.display()
        )));
    }
    let column = |name: &str| header.iter().position(|h| *h == name);
    let series = |i: usize| {
        rows.iter()
            .map(|r| (r[0], r.get(i).copied().unwrap_or(f64::NAN)))
            .collect::<Vec<_>>()
    };
    let thetas: Vec<(usize, &str)> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| h.starts_with("theta_"))
        .map(|(i, h)| (i, *h))
        .collect();
    let out = run.join("learning.png");
    let last = rows.last().map_or(0.0, |r| r[0]);
    if let (false, PlantConfig::Linear(plant)) = (thetas.is_empty(), &experiment.plant) {
        // A run trained with --no-check may have no exact answer to draw.
        let star = solve_gare(plant).ok().map(|s| row_major(&s.theta_star));
        // Each exact gain named after its trained one, so the legend maps to the lines.
        let star_labels: Vec<String> = thetas
            .iter()
            .map(|(_, name)| format!("{name}* (exact)"))
            .collect();
        let mut curves = Vec::new();
        for (k, (i, name)) in thetas.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            curves.push(Line {
                points: series(*i),
                color,
                label: name,
                dashed: false,
            });
            if let Some(star) = &star {
                curves.push(Line {
                    points: vec![(1.0, star[k]), (last, star[k])],
                    color,
                    label: &star_labels[k],
                    dashed: true,
                });
            }
        }
        figures::panels(
            &out,
            &[Panel {
                title: format!(
                    "{}: policy weights theta against the game Riccati answer theta*",
                    experiment.name
                ),
                x_label: "iteration",
                y_label: "theta",
                lines: curves,
            }],
        )?;
    } else {
        let (abs, mean) = (
            column("mean_abs_h").unwrap_or(1),
            column("mean_h").unwrap_or(2),
        );
        figures::panels(
            &out,
            &[
                Panel {
                    title: format!("{}: value loss mean|H|", experiment.name),
                    x_label: "iteration",
                    y_label: "mean |H|",
                    lines: vec![Line {
                        points: series(abs),
                        color: BLUE,
                        label: "mean|H|",
                        dashed: false,
                    }],
                },
                Panel {
                    title: "policy loss mean H".into(),
                    x_label: "iteration",
                    y_label: "mean H",
                    lines: vec![Line {
                        points: series(mean),
                        color: RED,
                        label: "mean H",
                        dashed: false,
                    }],
                },
            ],
        )?;
    }
    Ok(out)
}
