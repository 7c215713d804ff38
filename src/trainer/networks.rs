//! A run's networks from its experiment: zero-initialised for a fresh run,
//! or read from a checkpoint for `tpi act`, `eval` and `export`, which need
//! the networks alone (no optimiser states, no state set).

use std::path::{Path, PathBuf};

use clap::ValueEnum;

use super::structure::{self, Structure};
use super::{DISTURBANCE_STREAM, POLICY_STREAM, VALUE_STREAM, stream};
use crate::approximator::{Networks, Policy, Value};
use crate::experiment::{Algorithm, Experiment};
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::iteration::optimizer::AVERAGE_SUFFIX;
use crate::trainer::checkpoint::{self, CheckpointState};

/// Which weights of a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Weights {
    /// The trained iterate, as the run left it.
    Last,
    /// The iterate average (`[optimizer.average]`; runs that keep one).
    Average,
    /// The iterate the value check found cheapest by its worst-case
    /// estimate (the fresh networks included).
    Best,
}

/// File-name suffix of the best iterate's records.
pub const BEST_SUFFIX: &str = ".best";

/// Zero-initialised networks of a validated experiment with its structure,
/// each drawn from its own random stream of the experiment's seed.
pub fn fresh(experiment: &Experiment, structure: &Structure, compute: &Compute) -> Networks {
    let dims = experiment.plant.dims();
    let seed = experiment.seed;
    let mirror = structure.mirror.as_ref();
    let bounds = [
        &experiment.state_set.lower[..],
        &experiment.state_set.upper[..],
    ];
    let disturbance = (experiment.algorithm == Algorithm::Tpi).then(|| {
        Policy::new(
            &experiment.disturbance.as_policy(),
            bounds,
            dims.q,
            compute,
            &mut stream(seed, DISTURBANCE_STREAM),
            mirror.map(|m| (&m.states[..], &m.disturbances[..])),
            structure.anchors[1].clone(),
        )
        .expect("the disturbance is an approximator (validated)")
    });
    Networks {
        value: Value::new(
            &experiment.value,
            bounds,
            compute,
            &mut stream(seed, VALUE_STREAM),
            structure.prior.clone(),
            mirror.map(|m| &m.states[..]),
        ),
        policy: Policy::new(
            &experiment.policy,
            bounds,
            dims.m,
            compute,
            &mut stream(seed, POLICY_STREAM),
            mirror.map(|m| (&m.states[..], &m.controls[..])),
            structure.anchors[0].clone(),
        ),
        disturbance,
    }
}

/// The `weights` networks of a checkpoint folder and its state (read by
/// [`checkpoint::read_state`]), in `compute`, and a description of them
/// (`"last"`, or the iterations the average covers).
fn load(
    folder: &Path,
    state: &CheckpointState,
    weights: Weights,
    compute: &Compute,
) -> Result<(Networks, String)> {
    let experiment = &state.experiment;
    // The mirror was checked when the run started.
    let structure = structure::resolve(experiment, None)?;
    let networks = fresh(experiment, &structure, compute);
    match weights {
        Weights::Last => Ok((networks.load(folder, "")?, "last".to_string())),
        Weights::Best => {
            let best = state.best.ok_or_else(|| {
                Error::input(format!(
                    "{}: no value check has run by this checkpoint, so there is no best iterate; use `--weights last`",
                    folder.display()
                ))
            })?;
            let description = format!(
                "best iterate, iteration {} (worst-case estimate {:.4} from the value check's starts)",
                best.iteration, best.cost
            );
            Ok((networks.load(folder, BEST_SUFFIX)?, description))
        }
        Weights::Average => {
            let window = match (experiment.optimizer.average, state.average) {
                (Some(kind), Some(counts)) => counts.first.map(|first| (kind, first)),
                _ => {
                    return Err(Error::input(format!(
                        "{}: this run keeps no iterate average (set [optimizer.average] to keep one); use `--weights last`",
                        folder.display()
                    )));
                }
            };
            let (kind, first) = window.ok_or_else(|| {
                Error::input(format!(
                    "{}: the iterate average's window has not begun at this checkpoint; use `--weights last`",
                    folder.display()
                ))
            })?;
            let description = format!(
                "average of iterations {first}..{} ({})",
                state.iteration,
                kind.name()
            );
            Ok((networks.load(folder, AVERAGE_SUFFIX)?, description))
        }
    }
}

/// A checkpoint's networks with where they came from.
pub struct Loaded {
    /// The checkpoint folder.
    pub folder: PathBuf,
    /// Its state (iteration, experiment, ...).
    pub state: CheckpointState,
    /// The networks.
    pub networks: Networks,
    /// Which weights they are (`"last"`, or the average's iterations).
    pub weights: String,
}

/// The `weights` networks of a checkpoint folder, or of a run folder's
/// newest checkpoint.
pub fn load_checkpoint(path: &Path, weights: Weights) -> Result<Loaded> {
    load_checkpoint_in(path, weights, None)
}

/// [`load_checkpoint`] in `compute` (`None`: the run's own backend), so that
/// an evaluation's tensors and the networks' share a device: runs trained
/// on different backends are audited side by side.
pub fn load_checkpoint_in(
    path: &Path,
    weights: Weights,
    compute: Option<&Compute>,
) -> Result<Loaded> {
    let folder = checkpoint::resolve(path)?;
    let state = checkpoint::read_state(&folder)?;
    let own;
    let compute = match compute {
        Some(compute) => compute,
        None => {
            own = Compute::new(state.experiment.backend, state.experiment.precision);
            &own
        }
    };
    let (networks, weights) = load(&folder, &state, weights, compute)?;
    Ok(Loaded {
        folder,
        state,
        networks,
        weights,
    })
}
