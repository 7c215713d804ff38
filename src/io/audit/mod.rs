//! An audit's files: `audit.json` (everything), `audit.csv` (a row per start
//! and per amplitude of each controller), `audit.md` (the tables),
//! `audit-gain.png` (the gain against the amplitude, every controller, with
//! gamma and the loop norms) and `audit-worst-<controller>.png` (the worst
//! disturbance found and the states it drives).
//!
//! The tables are `tables.rs`, the figures `figures.rs`.

mod figures;
mod tables;

pub use tables::{csv, seeds_table, table};

use std::path::{Path, PathBuf};

use serde_json::{Value as Json, json};

use self::figures::{gain_figure, maps_figure, slug, worst_figure};
use super::write_atomic;
use crate::error::{Error, Result};
use crate::evaluation::audit::{
    AuditPlant, AuditSettings, ControllerAudit, Starts, StateMap, StepRule,
};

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
                "dt faithful per controller (at most {} s, checked at half)",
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
