//! What `tpi simulate` writes: one CSV per controller and start, named
//! columns in the plant's names; one figure of every state, control and
//! disturbance against time; and `simulate.json`, the costs and files.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::evaluation::simulation::Trace;
use crate::foundation::error::{Error, Result};
use crate::io::figures::{self, COLORS, Line, Panel, slug};
use crate::io::write_atomic;
use crate::problem::plant::Labels;

/// `simulate.json`: how the loops ran and what each paid.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimulationReport {
    /// The experiment.
    pub experiment: String,
    /// The horizon (s).
    pub horizon: f64,
    /// The step (s).
    pub dt: f64,
    /// The integrator.
    pub integrator: String,
    /// The disturbance: `zero`, `trained`, `worst`, a formula or a file.
    pub disturbance: String,
    /// One entry per controller and start.
    pub runs: Vec<SimulatedRun>,
}

/// One controller from one start.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimulatedRun {
    /// The controller's label.
    pub controller: String,
    /// `x0`.
    pub start: Vec<f64>,
    /// `J = int [c - gamma^2 |w|^2] dt`.
    pub cost: f64,
    /// Its CSV, in the output folder.
    pub csv: String,
}

/// The CSV's column names: the time, then the plant's names; the time is
/// `t` unless the plant names something `t`.
pub fn columns(labels: &Labels, q: usize) -> Vec<String> {
    let names: Vec<String> = labels
        .states
        .iter()
        .chain(&labels.controls)
        .chain(&labels.disturbances(q))
        .map(|(n, _)| n.clone())
        .collect();
    let time = match names.iter().any(|n| n == "t") {
        true => "time",
        false => "t",
    };
    std::iter::once(time.to_string()).chain(names).collect()
}

/// Write every trace's CSV, the figure and `simulate.json` in `folder`;
/// the paths written, the report first.
pub fn write(
    folder: &Path,
    report_base: SimulationReport,
    labels: &Labels,
    traces: &[Trace],
) -> Result<(SimulationReport, Vec<PathBuf>)> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let q = traces.first().map_or(0, |t| t.disturbances[0].len());
    let header = columns(labels, q).join(",");
    let per_controller = |label: &str| traces.iter().filter(|t| t.label == label).count();
    let mut report = report_base;
    let mut files = Vec::new();
    let mut index = std::collections::HashMap::<String, usize>::new();
    for trace in traces {
        let k = index.entry(trace.label.clone()).or_default();
        *k += 1;
        let name = match per_controller(&trace.label) {
            1 => format!("{}.csv", slug(&trace.label)),
            _ => format!("{}.start-{}.csv", slug(&trace.label), k),
        };
        let mut text = format!("{header}\n");
        for (i, t) in trace.time.iter().enumerate() {
            let row = std::iter::once(*t)
                .chain(trace.states[i].iter().copied())
                .chain(trace.controls[i].iter().copied())
                .chain(trace.disturbances[i].iter().copied())
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(",");
            let _ = writeln!(text, "{row}");
        }
        let path = folder.join(&name);
        write_atomic(&path, text.as_bytes())?;
        files.push(path);
        report.runs.push(SimulatedRun {
            controller: trace.label.clone(),
            start: trace.start.clone(),
            cost: trace.cost,
            csv: name,
        });
    }
    let figure = folder.join("simulate.png");
    figure_of(&figure, labels, traces)?;
    files.push(figure);
    let json = folder.join("simulate.json");
    let text = serde_json::to_string_pretty(&report).expect("the report serialises");
    write_atomic(&json, text.as_bytes())?;
    files.insert(0, json);
    Ok((report, files))
}

fn figure_of(path: &Path, labels: &Labels, traces: &[Trace]) -> Result<()> {
    let q = traces.first().map_or(0, |t| t.disturbances[0].len());
    let titles = titles(labels, q);
    figures::grid(path, &panels(&titles, traces), 2)
}

/// The panels' titles: each state's, control's and disturbance's name
/// with its unit (`theta [rad]`).
pub fn titles(labels: &Labels, q: usize) -> Vec<String> {
    labels
        .states
        .iter()
        .chain(&labels.controls)
        .chain(&labels.disturbances(q))
        .map(|(name, unit)| match unit.is_empty() {
            true => name.clone(),
            false => format!("{name} [{unit}]"),
        })
        .collect()
}

/// Every state, control and disturbance against time, a panel each titled
/// by `titles`, the controllers in colours (every start of one in its
/// colour, one legend entry).
fn panels<'a>(titles: &'a [String], traces: &'a [Trace]) -> Vec<Panel<'a>> {
    let mut controllers: Vec<&str> = Vec::new();
    for t in traces {
        if !controllers.contains(&t.label.as_str()) {
            controllers.push(&t.label);
        }
    }
    // Column `i` of a trace's states, then controls, then disturbances.
    let value = |t: &Trace, k: usize, i: usize| -> f64 {
        let (n, m) = (t.states[k].len(), t.controls[k].len());
        match i {
            i if i < n => t.states[k][i],
            i if i < n + m => t.controls[k][i - n],
            i => t.disturbances[k][i - n - m],
        }
    };
    titles
        .iter()
        .enumerate()
        .map(|(i, title)| {
            let mut seen = Vec::new();
            let lines = traces
                .iter()
                .map(|t| {
                    let c = controllers
                        .iter()
                        .position(|l| *l == t.label)
                        .expect("listed");
                    let first = !seen.contains(&c);
                    seen.push(c);
                    Line {
                        points: (0..t.time.len())
                            .map(|k| (t.time[k], value(t, k, i)))
                            .collect(),
                        color: COLORS[c % COLORS.len()],
                        label: if first { t.label.as_str() } else { "" },
                        dashed: false,
                    }
                })
                .collect();
            Panel {
                title: title.clone(),
                x_label: "t [s]",
                y_label: title.as_str(),
                lines,
            }
        })
        .collect()
}
