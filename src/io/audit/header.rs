//! What an audit's files and tables say about it besides the results: the
//! experiment, `gamma`, the settings, the starts.

use serde_json::{Value as Json, json};

use crate::evaluation::audit::{AuditPlant, AuditSettings, Starts, StepRule};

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
                crate::iteration::closed_loop::Integrator::Euler => "euler",
                crate::iteration::closed_loop::Integrator::Rk4 => "rk4",
            },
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
