//! What an experiment's structure settings make of the networks: the value
//! prior's `P` and operating point, and the mirror symmetry, checked against
//! the plant before the first iteration (docs/design.md "The Riccati value prior" and "Symmetry").

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::approximator::{
    AnchorValues, PolicyMlpConfig, PriorSettings, PriorValues, Scale, ValueConfig, cholesky,
    symmetrised,
};
use crate::experiment::{Algorithm, Experiment};
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Disturbance, Law, LinearFeedback};
use crate::iteration::state_set::StateSpace;
use crate::iteration::value_check;
use crate::problem::gare::GareSolution;
use crate::problem::plant::{self, Linearisation, MirrorSigns, Plant, check_mirror, linearise};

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
    /// The linear laws the control and disturbance networks are anchored
    /// at, where they ask for one (`anchor = "riccati"`).
    pub anchors: [Option<AnchorValues>; 2],
    /// The linearisation's worst disturbance `w = L (x - x_e)`: `L` (q x n)
    /// and `x_e`, where its game Riccati equation has a solution (the value
    /// check's worst-case estimate).
    pub worst_case: Option<(DMatrix<f64>, Vec<f64>)>,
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
    let prior = match experiment.value.prior() {
        None => None,
        Some(settings) => Some(prior(
            experiment,
            plant.as_ref(),
            settings,
            mirror.as_ref(),
        )?),
    };
    if let (ValueConfig::Blend(_), Some((values, _))) = (&experiment.value, &prior) {
        let n = values.state.len();
        if cholesky(&values.p, n).is_none() {
            return Err(fail(
                "value.P",
                format!(
                    "P = {:?} is not positive definite: the blend's learnt quadratic starts at its Cholesky factor",
                    values.p
                ),
            ));
        }
    }
    let linearisation = linearise(plant.as_ref(), &exact);
    let worst_case = linearisation
        .riccati(true)
        .ok()
        .map(|solution| (solution.eta_star, linearisation.point.state.clone()));
    let anchors = anchors(
        experiment,
        &linearisation,
        prior.as_ref().map(|(values, _)| values),
        mirror.as_ref(),
    )?;
    Ok(Structure {
        prior,
        mirror,
        anchors,
        worst_case,
    })
}

/// The anchors of the control and the disturbance networks that ask for
/// one: the greedy pair of `V = c q` linearised at `x_e`,
/// `K_u = -R^-1 B' c P` and `K_w = gamma^-2 D' c P`, with the value prior's
/// `c` and `P` (with none, `c = 1` and the Riccati `P`: `theta*`, `eta*`),
/// made exactly equivariant under the mirror, `K = (K + S K R) / 2`.
fn anchors(
    experiment: &Experiment,
    linearisation: &Linearisation,
    prior: Option<&PriorValues>,
    mirror: Option<&MirrorSigns>,
) -> Result<[Option<AnchorValues>; 2]> {
    let asks = |mlp: Option<&PolicyMlpConfig>| mlp.is_some_and(|m| m.anchor.is_some());
    let control = asks(experiment.policy.mlp());
    let disturbance = experiment.algorithm == Algorithm::Tpi && asks(experiment.disturbance.mlp());
    if !(control || disturbance) {
        return Ok([None, None]);
    }
    let point = &linearisation.point;
    let n = point.state.len();
    let cp = match prior {
        Some(values) => DMatrix::from_row_slice(n, n, &values.p) * values.scale,
        None => {
            let game = experiment.algorithm == Algorithm::Tpi;
            let field = if control {
                "policy.anchor"
            } else {
                "disturbance.anchor"
            };
            linearisation
                .riccati(game)
                .map_err(|e| {
                    fail(
                        field,
                        format!(
                            "the Riccati equation of the plant linearised at x_e = {:?}, u_e = {:?} has no usable solution ({e}); remove the anchor",
                            point.state, point.control
                        ),
                    )
                })?
                .p
        }
    };
    let r = crate::problem::gare::dmatrix(&point.r);
    let r_inverse = r.try_inverse().ok_or_else(|| {
        fail(
            "policy.anchor",
            "the control cost R is singular".to_string(),
        )
    })?;
    // K_ji (1 + S_j R_i) / 2: the part of K that the mirror keeps.
    let anchor = |gain: DMatrix<f64>, control: Vec<f64>, outputs: Option<&[f64]>| {
        let (k, n) = gain.shape();
        let gain = (0..k * n)
            .map(|idx| {
                let (j, i) = (idx / n, idx % n);
                match (mirror, outputs) {
                    (Some(m), Some(s)) => 0.5 * gain[(j, i)] * (1.0 + s[j] * m.states[i]),
                    _ => gain[(j, i)],
                }
            })
            .collect();
        AnchorValues {
            gain,
            state: point.state.clone(),
            control,
        }
    };
    let u = control.then(|| {
        anchor(
            -(&r_inverse * linearisation.b.transpose() * &cp),
            point.control.clone(),
            mirror.map(|m| &m.controls[..]),
        )
    });
    let w = disturbance.then(|| {
        anchor(
            linearisation.d.transpose() * &cp / point.gamma.powi(2),
            vec![0.0; linearisation.d.ncols()],
            mirror.map(|m| &m.disturbances[..]),
        )
    });
    Ok([u, w])
}

/// The prior's constants and its network's starting shift: `P` given, or
/// the Riccati solution of the plant linearised at its operating point (the
/// game's for TPI), made exactly symmetric and invariant under the mirror;
/// the scale given or calibrated ([`calibrate`]).
fn prior(
    experiment: &Experiment,
    plant: &dyn Plant,
    settings: PriorSettings,
    mirror: Option<&MirrorSigns>,
) -> Result<(PriorValues, f64)> {
    let point = plant.operating_point();
    let n = point.state.len();
    let linearisation = linearise(plant, &Compute::exact());
    let solve = || {
        let game = experiment.algorithm == Algorithm::Tpi;
        linearisation.riccati(game).map_err(|e| {
            fail(
                "value.prior",
                format!(
                    "the Riccati equation of the plant linearised at x_e = {:?}, u_e = {:?} has no usable solution ({e}); give `P`, or set `kind = \"none\"`",
                    point.state, point.control
                ),
            )
        })
    };
    let p = match settings.p {
        Some(rows) => rows.concat(),
        None => solve()?.p.transpose().iter().copied().collect(),
    };
    let p: Vec<f64> = (0..n * n)
        .map(|k| 0.5 * (p[k] + p[(k % n) * n + k / n]))
        .collect();
    let p = match mirror {
        Some(m) => symmetrised(&p, &m.states),
        None => p,
    };
    let scale = match settings.scale {
        Scale::Given(c) => c,
        Scale::Calibrated => calibrate(experiment, plant, &linearisation, &solve()?, &p)?,
    };
    if settings.floor >= scale {
        return Err(fail(
            "value.prior.floor",
            format!(
                "{} is not below the scale c = {scale}: V = c q at the start must lie above the floor",
                settings.floor
            ),
        ));
    }
    Ok((
        PriorValues {
            p,
            state: point.state,
            scale,
            form: settings.form,
            floor: settings.floor,
        },
        settings.form.shift(scale, settings.floor),
    ))
}

/// The calibrated scale `c = sum J / sum q(x0)`: the cost `J` the
/// linearisation's controller pays (saturated as the policy head would be;
/// against its worst disturbance, bounded as the disturbance network is,
/// for TPI) from the value check's starts, drawn with seed 0 so every seed
/// shares the prior, over the value check's horizon. `P` alone is the
/// linearisation's cost-to-go, which a saturated plant can pay several
/// times over (docs/results.md).
pub fn calibrate(
    experiment: &Experiment,
    plant: &dyn Plant,
    linearisation: &Linearisation,
    solution: &GareSolution,
    p: &[f64],
) -> Result<f64> {
    let exact = Compute::exact();
    let point = &linearisation.point;
    let check = &experiment.value_check;
    let x0 = value_check::starts(
        &StateSpace::new(&experiment.state_set),
        check.starts,
        0,
        &exact,
    );
    let controller = Law::Riccati(LinearFeedback::new(
        solution.theta_star.clone(),
        &point.state,
        point.control.clone(),
        experiment.policy_bound(),
        &exact,
    ));
    // The plain Riccati solution (DGPI's) has no disturbance gain.
    let worst = (experiment.algorithm == Algorithm::Tpi).then(|| {
        LinearFeedback::new(
            solution.eta_star.clone(),
            &point.state,
            vec![0.0; experiment.plant.dims().q],
            experiment.disturbance_bound(),
            &exact,
        )
    });
    let w = match &worst {
        Some(worst) => Disturbance::Linear(worst),
        None => Disturbance::Zero,
    };
    let horizon = check.rollout_horizon(experiment.state_set.dt);
    let j = value_check::paid(plant, &controller, &w, x0.clone(), horizon);
    let starts = crate::foundation::compute::to_vec(x0);
    let n = point.state.len();
    let q: f64 = starts
        .chunks(n)
        .map(|x| {
            let e: Vec<f64> = x.iter().zip(&point.state).map(|(a, b)| a - b).collect();
            (0..n * n).map(|k| e[k / n] * p[k] * e[k % n]).sum::<f64>()
        })
        .sum();
    let c = j.iter().sum::<f64>() / q;
    if c.is_finite() && c > 0.0 {
        Ok(c)
    } else {
        Err(fail(
            "value.prior.scale",
            format!(
                "calibration failed: the linearisation's controller pays {} from the initial states where q sums to {q}; give a number",
                j.iter().sum::<f64>()
            ),
        ))
    }
}
