//! The law a run's networks give, decided in one place for every consumer
//! (the audit and simulation's `-c RUN`, the tracking evaluation, `tpi act`,
//! the training's end check): its policy network where it has one, else
//! the greedy law of its value against the run's own plant.

use std::sync::Arc;

use crate::approximator::{Policy, Value};
use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{GreedyLaw, Law};
use crate::problem::plant;

/// The law of `run`'s networks, the policy network's or the value's greedy
/// law.
pub fn run_law(
    run: &Experiment,
    policy: Option<Policy>,
    value: Value,
    compute: &Compute,
) -> Result<Law> {
    match policy {
        Some(policy) => Ok(Law::Policy(policy)),
        None => greedy_law(run, value, compute),
    }
}

/// The greedy law of `value` for `run`'s plant (built in `compute`), with
/// [`Experiment::greedy_config`]; an error for a plant that is not affine
/// in its inputs.
pub fn greedy_law(run: &Experiment, value: Value, compute: &Compute) -> Result<Law> {
    let model: Arc<dyn plant::Plant> = Arc::from(plant::build(&run.plant, compute));
    GreedyLaw::new(model, &run.greedy_config(), value, compute)
        .map(Law::Greedy)
        .map_err(|e| Error::input(format!("`{}`: {e}", run.name)))
}
