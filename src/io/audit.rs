//! An audit's files: `audit.json` (everything), `audit.csv` (a row per start
//! and per amplitude of each controller), `audit.md` (the tables),
//! `audit-gain.png` (the gain against the amplitude, every controller, with
//! gamma and the loop norms) and `audit-worst-<controller>.png` (the worst
//! disturbance found and the states it drives).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::style::{BLACK, BLUE, CYAN, GREEN, MAGENTA, RED, RGBColor};
use serde_json::{Value as Json, json};

use super::figures::{self, Line, Panel};
use super::write_atomic;
use crate::error::{Error, Result};
use crate::evaluation::audit::{
    AuditPlant, AuditSettings, ControllerAudit, Starts, StateMap, StepRule,
};

const COLORS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, RGBColor(200, 120, 0)];

/// What an audit covered, for its files and its table's header.
pub struct AuditHeader {
    /// The experiment.
    pub experiment: String,
    /// `gamma`.
    pub gamma: f64,
    /// The settings as JSON (horizon, dt, integrator, starts, ...).
    pub settings: Json,
    /// One line saying the same.
    pub summary: String,
    /// The states' names.
    pub states: Vec<String>,
}

impl AuditHeader {
    /// What an audit of `target` with `settings` from `starts` starts covers.
    pub fn new(target: &AuditPlant, settings: &AuditSettings, starts: usize) -> Self {
        let horizon = settings.horizon();
        let bound = settings
            .w_max
            .as_ref()
            .map_or("w unbounded".to_string(), |b| format!("|w| <= {b:?}"));
        let drawn = match &settings.starts {
            Starts::Drawn { seed, .. } => format!("drawn with seed {seed}"),
            Starts::Given(_) => "from a file".into(),
        };
        let step = match settings.step {
            StepRule::Given => format!("dt = {} s", horizon.dt),
            StepRule::Faithful => format!(
                "dt the finest of the controllers' faithful steps (at most {} s; checked at half)",
                horizon.dt
            ),
        };
        let summary = format!(
            "Audit of `{}` (gamma {}): {starts} starts {drawn}, T = {} s, {step}, {:?}, {bound}, {} evaluations per ascent, {} restart(s).",
            target.experiment.name,
            target.gamma(),
            horizon.time(),
            settings.integrator,
            settings.ascent.steps,
            settings.restarts
        );
        Self {
            experiment: target.experiment.name.clone(),
            gamma: target.gamma(),
            settings: json!({
                "horizon": horizon.time(),
                "dt": horizon.dt,
                "step": match settings.step {
                    StepRule::Given => "given",
                    StepRule::Faithful => "faithful",
                },
                "integrator": settings.integrator,
                "starts": starts,
                "restarts": settings.restarts,
                "w_max": settings.w_max,
                "amplitudes": settings.amplitudes,
                "ascent_steps": settings.ascent.steps,
                "tolerance": settings.ascent.tolerance,
                "horizon_check": settings.horizon_check,
            }),
            summary,
            states: target
                .plant
                .labels()
                .states
                .iter()
                .map(|(n, _)| n.clone())
                .collect(),
        }
    }
}

fn number(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.5}")
    } else if v > 0.0 {
        "inf".into()
    } else {
        "nan".into()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), number)
}

/// The tables: worst-case cost, then the gains, then the notes.
pub fn table(header: &AuditHeader, audits: &[ControllerAudit]) -> String {
    let mut out = format!("{}\n\n", header.summary);
    out.push_str(
        "Worst-case cost over the starts (means; sup J found by gradient ascent on w):\n\n",
    );
    out.push_str("| controller | J(w=0) | J(trained w) | sup J | sup J max | V(x0) | V*(x0) | excess mean / max | unbounded | left the state set |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for a in audits {
        let mean = |f: &dyn Fn(&crate::evaluation::audit::StartAudit) -> Option<f64>| {
            let v: Vec<f64> = a.starts.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let (worst_mean, worst_max, unbounded) = a.worst_cost();
        let excess = a.excess().map_or(String::new(), |(m, x)| {
            format!("{:+.2}% / {:+.2}%", 100.0 * m, 100.0 * x)
        });
        let left = a.starts.iter().filter(|s| s.left_state_set).count();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {}/{} |",
            a.label,
            opt(mean(&|s| Some(s.j_zero))),
            opt(mean(&|s| s.j_trained_disturbance)),
            number(worst_mean),
            number(worst_max),
            opt(mean(&|s| s.v_trained)),
            opt(mean(&|s| s.v_star)),
            excess,
            unbounded,
            a.starts.len(),
            left,
            a.starts.len()
        );
    }
    if audits.iter().any(|a| !a.gains.is_empty()) {
        let _ = write!(
            out,
            "\nAttained L2 gain g(r) from the operating point (gamma = {}; g at T, then extrapolated in T; * = exceeds gamma):\n\n| controller |",
            header.gamma
        );
        let amplitudes: Vec<f64> = audits[0].gains.iter().map(|g| g.amplitude).collect();
        for r in &amplitudes {
            let _ = write!(out, " r = {r:.4} |");
        }
        out.push_str(" loop norm | int c dt at x_e, w = 0 |\n|---|");
        for _ in 0..=amplitudes.len() + 1 {
            out.push_str("---|");
        }
        out.push('\n');
        for a in audits {
            let _ = write!(out, "| {} |", a.label);
            for g in &a.gains {
                let mark = if g.attains_gamma { "" } else { " *" };
                let ext = g
                    .gain_extrapolated
                    .map_or(String::new(), |e| format!(" ({})", number(e)));
                let _ = write!(out, " {}{ext}{mark} |", number(g.gain));
            }
            let norm = a
                .norm
                .as_ref()
                .map_or("unstable or not linearisable".into(), |n| {
                    format!(
                        "{} ({})",
                        number(n.value),
                        if n.exact { "exact" } else { "linearised" }
                    )
                });
            let _ = writeln!(out, " {norm} | {} |", number(a.cost_at_rest));
        }
    }
    out.push('\n');
    for a in audits {
        let stiffest = a.step_choice.map_or(String::new(), |c| {
            format!(" (its loop's |lambda| up to {:.1}/s)", c.stiffest)
        });
        let _ = writeln!(
            out,
            "{}: {} ascent steps in {:.1} s; dt = {} s{stiffest}, halving it moves the figures by {:.2}%",
            a.label,
            a.evaluations,
            a.seconds,
            a.dt,
            100.0 * a.step_check.change()
        );
    }
    for a in audits {
        for note in &a.notes {
            let _ = writeln!(out, "\nnote, {}: {note}", a.label);
        }
    }
    out
}

/// `audit.csv`: a row per start and per amplitude of each controller.
pub fn csv(audits: &[ControllerAudit]) -> String {
    let mut out = String::from(
        "controller,kind,index,state_or_amplitude,j_zero,j_trained_disturbance,j_worst,j_worst_half_horizon,v_trained,v_star,gain,gain_half_horizon,gain_extrapolated,energy,search,flag\n",
    );
    for a in audits {
        for (i, s) in a.starts.iter().enumerate() {
            let state: Vec<String> = s.state.iter().map(|v| v.to_string()).collect();
            let _ = writeln!(
                out,
                "{},start,{i},\"{}\",{},{},{},{},{},{},,,,,{},{}",
                a.label,
                state.join(" "),
                number(s.j_zero),
                opt(s.j_trained_disturbance),
                number(s.j_worst),
                opt(s.j_worst_half_horizon),
                opt(s.v_trained),
                opt(s.v_star),
                s.search,
                if s.left_state_set {
                    "left_state_set"
                } else {
                    ""
                }
            );
        }
        for (i, g) in a.gains.iter().enumerate() {
            let _ = writeln!(
                out,
                "{},gain,{i},{},,,,,,,{},{},{},{},{},{}",
                a.label,
                g.amplitude,
                number(g.gain),
                opt(g.gain_half_horizon),
                opt(g.gain_extrapolated),
                number(g.energy),
                g.search,
                if g.attains_gamma {
                    "attains_gamma"
                } else {
                    "exceeds_gamma"
                }
            );
        }
    }
    out
}

/// A file-name-safe form of a label.
fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

fn gain_figure(path: &Path, header: &AuditHeader, audits: &[ControllerAudit]) -> Result<()> {
    let amplitudes: Vec<f64> = audits[0].gains.iter().map(|g| g.amplitude).collect();
    let (first, last) = (amplitudes[0], amplitudes[amplitudes.len() - 1]);
    let flat = |y: f64| vec![(first.log10(), y), (last.log10(), y)];
    let labels: Vec<String> = audits
        .iter()
        .map(|a| match &a.norm {
            Some(n) => format!(
                "{} norm ({})",
                a.label,
                if n.exact { "exact" } else { "lin." }
            ),
            None => String::new(),
        })
        .collect();
    let mut lines = vec![Line {
        points: flat(header.gamma),
        color: BLACK,
        label: "gamma",
        dashed: true,
    }];
    for (i, a) in audits.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        lines.push(Line {
            points: a
                .gains
                .iter()
                .filter(|g| g.gain.is_finite())
                .map(|g| (g.amplitude.log10(), g.gain_extrapolated.unwrap_or(g.gain)))
                .collect(),
            color,
            label: &a.label,
            dashed: false,
        });
        if let Some(n) = &a.norm {
            lines.push(Line {
                points: flat(n.value),
                color,
                label: &labels[i],
                dashed: true,
            });
        }
    }
    figures::panels(
        path,
        &[Panel {
            title: format!(
                "{}: attained L2 gain from the operating point (extrapolated in T)",
                header.experiment
            ),
            x_label: "log10 amplitude r = |w|_2",
            y_label: "g(r)",
            lines,
        }],
    )
}

fn worst_figure(path: &Path, header: &AuditHeader, audit: &ControllerAudit) -> Result<()> {
    let Some(worst) = &audit.worst else {
        return Ok(());
    };
    let q = worst.disturbance.first().map_or(0, Vec::len);
    let names: Vec<String> = (1..=q).map(|i| format!("w{i}")).collect();
    let mut panels = vec![Panel {
        title: format!(
            "{}: the worst disturbance found from start {}",
            audit.label,
            worst.start + 1
        ),
        x_label: "t [s]",
        y_label: "w",
        lines: (0..q)
            .map(|j| Line {
                points: worst
                    .time
                    .iter()
                    .zip(&worst.disturbance)
                    .map(|(t, w)| (*t, w[j]))
                    .collect(),
                color: COLORS[j % COLORS.len()],
                label: &names[j],
                dashed: false,
            })
            .collect(),
    }];
    panels.push(Panel {
        title: "the states it drives".into(),
        x_label: "t [s]",
        y_label: "x",
        lines: header
            .states
            .iter()
            .enumerate()
            .map(|(j, name)| Line {
                points: worst
                    .time
                    .iter()
                    .zip(&worst.states)
                    .map(|(t, x)| (*t, x[j]))
                    .collect(),
                color: COLORS[j % COLORS.len()],
                label: name,
                dashed: false,
            })
            .collect(),
    });
    figures::panels(path, &panels)
}

/// A colour from blue (low) through white to red (high).
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64, s: f64| (a + (b - a) * s).round() as u8;
    if t < 0.5 {
        let s = t / 0.5;
        RGBColor(
            mix(40.0, 255.0, s),
            mix(70.0, 255.0, s),
            mix(200.0, 255.0, s),
        )
    } else {
        let s = (t - 0.5) / 0.5;
        RGBColor(
            mix(255.0, 200.0, s),
            mix(255.0, 40.0, s),
            mix(255.0, 40.0, s),
        )
    }
}

/// `audit-maps.png`: each map as a heat map, three to a row; the `u` maps
/// share one colour scale and the `V` maps another, so they compare at a
/// glance.
fn maps_figure(path: &Path, header: &AuditHeader, maps: &[StateMap]) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| Error::io(path, format!("cannot draw the figure: {e}"));
    let cols = 3.min(maps.len());
    let rows = maps.len().div_ceil(cols);
    let root = BitMapBackend::new(path, (420 * cols as u32, 380 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let range = |value: bool| {
        maps.iter()
            .filter(|m| m.value == value)
            .flat_map(|m| m.values.iter().flatten().copied())
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    };
    let ranges = [range(false), range(true)];
    for (area, map) in root.split_evenly((rows, cols)).iter().zip(maps) {
        let [x, y] = &map.axes;
        let (lo, hi) = ranges[usize::from(map.value)];
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{} [{lo:.3}, {hi:.3}]", map.title),
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(x[0]..x[x.len() - 1], y[0]..y[y.len() - 1])
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(header.states[0].as_str())
            .y_desc(header.states[1].as_str())
            .disable_mesh()
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let (dx, dy) = ((x[1] - x[0]) / 2.0, (y[1] - y[0]) / 2.0);
        chart
            .draw_series(map.values.iter().enumerate().flat_map(|(j, row)| {
                row.iter().enumerate().map(move |(i, v)| {
                    let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
                    Rectangle::new(
                        [(x[i] - dx, y[j] - dy), (x[i] + dx, y[j] + dy)],
                        heat(t).filled(),
                    )
                })
            }))
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

/// What [`write`] wrote, and the figures it could not draw (the results
/// are written first, so a figure's failure loses nothing).
pub struct Written {
    /// The paths written.
    pub files: Vec<PathBuf>,
    /// One line per figure not drawn, saying why.
    pub failed: Vec<String>,
}

/// Write every file into `folder` (made if missing).
pub fn write(
    folder: &Path,
    header: &AuditHeader,
    audits: &[ControllerAudit],
    maps: &[StateMap],
) -> Result<Written> {
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let mut written = Vec::new();
    let document = json!({
        "experiment": header.experiment,
        "gamma": header.gamma,
        "settings": header.settings,
        "controllers": audits,
    });
    let text = serde_json::to_string_pretty(&document).expect("an audit serialises");
    for (name, contents) in [
        ("audit.json", text),
        ("audit.csv", csv(audits)),
        ("audit.md", table(header, audits)),
    ] {
        let path = folder.join(name);
        write_atomic(&path, contents.as_bytes())?;
        written.push(path);
    }
    let mut failed = Vec::new();
    let mut figure = |path: PathBuf, drawn: Result<()>| match drawn {
        Ok(()) => written.push(path),
        Err(e) => failed.push(format!("{}: not drawn: {e}", path.display())),
    };
    if audits
        .iter()
        .any(|a| a.gains.iter().any(|g| g.gain.is_finite()))
    {
        let path = folder.join("audit-gain.png");
        figure(path.clone(), gain_figure(&path, header, audits));
    }
    if !maps.is_empty() {
        let path = folder.join("audit-maps.png");
        figure(path.clone(), maps_figure(&path, header, maps));
    }
    for a in audits {
        if a.worst.is_some() {
            let path = folder.join(format!("audit-worst-{}.png", slug(&a.label)));
            figure(path.clone(), worst_figure(&path, header, a));
        }
    }
    Ok(Written {
        files: written,
        failed,
    })
}

/// Per seed and controller: the mean and largest `sup J` and the gain at
/// each amplitude (extrapolated in T), as markdown.
pub fn seeds_table(seeds: &[u64], audits: &[Vec<ControllerAudit>]) -> String {
    let Some(first) = audits.first().and_then(|a| a.first()) else {
        return String::new();
    };
    let mut out = String::from(
        "\n## Audit per seed (worst-case cost from the starts; gain g(r), extrapolated in T; * exceeds gamma)\n\n| seed | controller | sup J mean | sup J max | unbounded | left the state set |",
    );
    for g in &first.gains {
        let _ = write!(out, " g(r = {:.4}) |", g.amplitude);
    }
    out.push_str(" int c dt at x_e |\n|---|---|---|---|---|---|");
    for _ in 0..=first.gains.len() {
        out.push_str("---|");
    }
    out.push('\n');
    for (seed, seed_audits) in seeds.iter().zip(audits) {
        for a in seed_audits {
            let (mean, max, unbounded) = a.worst_cost();
            let left = a.starts.iter().filter(|s| s.left_state_set).count();
            let _ = write!(
                out,
                "| {seed} | {} | {} | {} | {unbounded} | {left} |",
                a.label,
                number(mean),
                number(max)
            );
            for g in &a.gains {
                let mark = if g.attains_gamma { "" } else { " *" };
                let _ = write!(
                    out,
                    " {}{mark} |",
                    number(g.gain_extrapolated.unwrap_or(g.gain))
                );
            }
            let _ = writeln!(out, " {} |", number(a.cost_at_rest));
        }
    }
    out
}
