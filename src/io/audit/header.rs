//! What an audit's files and tables say about it besides the results: the
//! experiment, `gamma`, the settings, the starts.

use serde::Serialize;

use crate::evaluation::audit::{AuditPlant, AuditSettings, Starts, StepRule};
use crate::iteration::closed_loop::Integrator;

/// The settings an audit ran with, as `audit.json` gives them.
#[derive(Debug, Clone, Serialize)]
pub struct SettingsEntry {
    /// `T` in seconds.
    pub horizon: f64,
    /// The step in seconds.
    pub dt: f64,
    /// `given` or `faithful`.
    pub step: &'static str,
    /// Euler or RK4.
    pub integrator: Integrator,
    /// The starts audited.
    pub starts: usize,
    /// Restarts of each ascent.
    pub restarts: usize,
    /// The disturbance's bound per channel, where given.
    pub w_max: Option<Vec<f64>>,
    /// The amplitudes of the gain search.
    pub amplitudes: Vec<f64>,
    /// Evaluations per ascent.
    pub ascent_steps: usize,
    /// The ascent's relative tolerance.
    pub tolerance: f64,
    /// Whether the horizon was checked against half of it.
    pub horizon_check: bool,
}

/// What an audit covered, for its files and its table's header.
pub struct AuditHeader {
    /// The experiment.
    pub experiment: String,
    /// `gamma`.
    pub gamma: f64,
    /// The settings.
    pub settings: SettingsEntry,
    /// One line saying the same.
    pub summary: String,
    /// The states' names with their units (`theta [rad]`).
    pub states: Vec<String>,
    /// The disturbances' names with their units.
    pub disturbances: Vec<String>,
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
            "Audit of `{}` (gamma {}): {starts} starts {drawn}, T = {} s, {step}, {}, {bound}, {} evaluations per ascent, {} restart(s).",
            target.experiment.name,
            target.gamma(),
            horizon.time(),
            match settings.integrator {
                Integrator::Euler => "euler",
                Integrator::Rk4 => "rk4",
            },
            settings.ascent.steps,
            settings.restarts
        );
        Self {
            experiment: target.experiment.name.clone(),
            gamma: target.gamma(),
            settings: SettingsEntry {
                horizon: horizon.time(),
                dt: horizon.dt,
                step: match settings.step {
                    StepRule::Given => "given",
                    StepRule::Faithful => "faithful",
                },
                integrator: settings.integrator,
                starts,
                restarts: settings.restarts,
                w_max: settings.w_max.clone(),
                amplitudes: settings.amplitudes.clone(),
                ascent_steps: settings.ascent.steps,
                tolerance: settings.ascent.tolerance,
                horizon_check: settings.horizon_check,
            },
            summary,
            states: with_units(&target.plant.labels().states),
            disturbances: with_units(&target.plant.labels().disturbances(target.plant.dims().q)),
        }
    }
}

/// `name [unit]` per entry, `name` where the unit is empty.
fn with_units(names: &[(String, String)]) -> Vec<String> {
    names
        .iter()
        .map(|(n, u)| match u.is_empty() {
            true => n.clone(),
            false => format!("{n} [{u}]"),
        })
        .collect()
}
