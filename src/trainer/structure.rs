//! What an experiment's structure settings make of the networks: the value
//! prior's `P` and operating point, and the mirror symmetry, checked against
//! the plant before the first iteration (docs/design.md sections 6
//! and 7).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::approximator::{PriorForm, PriorValues, symmetrised};
use crate::compute::Compute;
use crate::error::{Error, Result};
use crate::experiment::{Algorithm, Experiment};
use crate::plant::{self, MirrorSigns, Plant, check_mirror, linearise};
use crate::state_set::StateSpace;

/// Random states at which a declared mirror is checked.
const MIRROR_SAMPLES: usize = 64;

/// The networks' structure for a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// The value prior's constants and the output bias that starts its
    /// network (`softplus(z + shift)`).
    pub prior: Option<(PriorValues, f64)>,
    /// The mirror the networks keep.
    pub mirror: Option<MirrorSigns>,
}

/// An input error naming the field (the caller names the file).
fn fail(field: &str, what: String) -> Error {
    Error::input(format!("field `{field}`: {what}"))
}

/// Resolve and check the structure of a validated experiment (in f64 on
/// burn-flex, whatever the run's backend); the mirror is checked at states of
/// `space` (`None`: not checked, for a run checked when it started).
pub fn resolve(experiment: &Experiment, space: Option<&StateSpace>) -> Result<Structure> {
    let exact = Compute::exact();
    let plant = plant::build(&experiment.plant, &exact);
    let mirror = experiment.network_mirror();
    if let (Some(m), Some(space)) = (&mirror, space) {
        // Its own generator: the check never moves the run's random streams.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        check_mirror(
            plant.as_ref(),
            m,
            [space.lower(), space.upper()],
            &exact,
            &mut rng,
            MIRROR_SAMPLES,
        )
        .map_err(|what| fail("symmetry", what))?;
    }
    let prior = match experiment.value_prior() {
        None => None,
        Some((form, given)) => Some(prior(
            experiment,
            plant.as_ref(),
            form,
            given,
            mirror.as_ref(),
        )?),
    };
    Ok(Structure { prior, mirror })
}

/// The prior's constants and its network's starting shift: `P` given, or
/// the Riccati solution of the plant linearised at its operating point (the
/// game's for TPI), made exactly symmetric and invariant under the mirror.
fn prior(
    experiment: &Experiment,
    plant: &dyn Plant,
    form: PriorForm,
    given: Option<&Vec<Vec<f64>>>,
    mirror: Option<&MirrorSigns>,
) -> Result<(PriorValues, f64)> {
    let point = plant.operating_point();
    let n = point.state.len();
    let p = match given {
        Some(rows) => rows.concat(),
        None => {
            let game = experiment.algorithm == Algorithm::Tpi;
            let solution = linearise(plant, &Compute::exact()).riccati(game).map_err(|e| {
                fail(
                    "value.prior",
                    format!(
                        "the Riccati equation of the plant linearised at x_e = {:?}, u_e = {:?} has no usable solution ({e}); give `P`, or set `kind = \"none\"`",
                        point.state, point.control
                    ),
                )
            })?;
            solution.p.transpose().iter().copied().collect()
        }
    };
    let p: Vec<f64> = (0..n * n)
        .map(|k| 0.5 * (p[k] + p[(k % n) * n + k / n]))
        .collect();
    let p = match mirror {
        Some(m) => symmetrised(&p, &m.states),
        None => p,
    };
    let (offset, shift) = form.constants();
    Ok((
        PriorValues {
            p,
            state: point.state,
            offset,
        },
        shift,
    ))
}
