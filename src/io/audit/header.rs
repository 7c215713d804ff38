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
