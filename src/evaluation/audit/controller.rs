//! The controllers an audit (and the tracking evaluation) drives: a
//! [`Law`] of the closed loop with what its training left beside it (the
//! trained disturbance and value, the training's step). Reading one from
//! what `--controller` names is input (`crate::io::controller`); what is
//! computed here is the linearisation's game controller `u = u_e + K (x -
//! x_e)` (`riccati`), saturated as the experiment's policy would be, and a
//! controller's Jacobian at the operating point.

use nalgebra::DMatrix;

use crate::approximator::{Approximator, Policy, Value};
use crate::experiment::Experiment;
use crate::foundation::compute::{BackendKind, Compute, to_vec};
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Law, LinearFeedback};
use crate::problem::plant::{self, linearise};

/// A controller to audit, with what its training left beside it.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Its name in tables and figures (`TPI seed0`, `riccati`, ...).
    pub label: String,
    /// `u(x)`.
    pub law: Law,
    /// TPI's trained disturbance `w(x)`, a checkpoint's.
    pub disturbance: Option<Policy>,
    /// The trained value `V(x)`, a checkpoint's.
    pub value: Option<Value>,
    /// The state set's step of the run it came from: a faithful audit
    /// steps no coarser.
    pub trained_step: Option<f64>,
}

/// The linearisation's game controller `K = -R^-1 B'P` at `(x_e, u_e)`.
pub fn riccati_gain(experiment: &Experiment) -> Result<LinearFeedbackParts> {
    let exact = Compute::exact();
    let plant = plant::build(&experiment.plant, &exact);
    let linearisation = linearise(plant.as_ref(), &exact);
    let solution = linearisation.riccati(true).map_err(|e| {
        let hint = crate::evaluation::raise_gamma_of(&linearisation);
        Error::input(format!(
            "`{}`: the linearisation has no game Riccati controller: {e}{hint}",
            experiment.name
        ))
    })?;
    Ok(LinearFeedbackParts {
        gain: solution.theta_star,
        disturbance_gain: solution.eta_star,
        p: solution.p,
        state: linearisation.point.state,
        control: linearisation.point.control,
    })
}

/// `K`, `L`, `x_e`, `u_e` of the linearisation's saddle point.
pub struct LinearFeedbackParts {
    /// `K`, m x n: `u* = u_e + K (x - x_e)`.
    pub gain: DMatrix<f64>,
    /// `L`, q x n: `w* = L (x - x_e)`.
    pub disturbance_gain: DMatrix<f64>,
    /// `P`, n x n: the value `(x - x_e)' P (x - x_e)` of the linearised game.
    pub p: DMatrix<f64>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
}

/// The linearisation's game controller for `experiment`'s plant, in
/// `compute`, saturated as the experiment's policy would be (`riccati`).
pub fn riccati(experiment: &Experiment, compute: &Compute) -> Result<Controller> {
    let parts = riccati_gain(experiment)?;
    Ok(Controller {
        label: "riccati".into(),
        law: Law::Riccati(LinearFeedback::new(
            parts.gain,
            &parts.state,
            parts.control,
            experiment.policy_bound(),
            compute,
        )),
        disturbance: None,
        value: None,
        trained_step: None,
    })
}

/// The controller's Jacobian `du/dx` at `x_e`: exact for a linear policy and
/// the Riccati controller, central differences otherwise; `None` where it is
/// not finite.
pub fn jacobian(law: &Law, x_e: &[f64], m: usize, compute: &Compute) -> Option<DMatrix<f64>> {
    let n = x_e.len();
    let k = match law {
        Law::Policy(Policy::Linear(map)) => {
            DMatrix::from_row_slice(m, n, &map.linear_weights().expect("a linear map's gains"))
        }
        Law::Riccati(f) => {
            let mut k = f.gain.clone();
            if let Some(s) = &f.saturation {
                for (i, (s, u)) in s.iter().zip(&f.control).enumerate() {
                    let slope = 1.0 - (u / s).tanh().powi(2);
                    k.row_mut(i).scale_mut(slope);
                }
            }
            k
        }
        _ => {
            let h = 1e-3;
            let rows: Vec<f64> = (0..2 * n)
                .flat_map(|r| {
                    let mut x = x_e.to_vec();
                    x[r / 2] += if r % 2 == 0 { h } else { -h };
                    x
                })
                .collect();
            let u = to_vec(law.control(compute.tensor(rows, 2 * n, n)));
            DMatrix::from_fn(m, n, |i, j| {
                (u[2 * j * m + i] - u[(2 * j + 1) * m + i]) / (2.0 * h)
            })
        }
    };
    k.iter().all(|v| v.is_finite()).then_some(k)
}

/// A compute for audits on the default backend in `experiment`'s precision.
pub fn compute_for(experiment: &Experiment) -> Compute {
    Compute::new(BackendKind::default(), experiment.precision)
}
