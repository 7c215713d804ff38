//! A controller's closed loop from given states, for a person to look at
//! (`tpi simulate`): the states, controls and disturbance against time,
//! and the cost paid, `J = int [c(x, u) - gamma^2 |w|^2] dt`. It is the
//! audit's rollout (the same plant, law, integrator and step), so `J` with
//! `w = 0` is the audit's `J(w = 0)` from the same start.

use burn::module::Module;
use burn::tensor::Tensor;

use super::audit::{AuditPlant, AuditSettings, Controller, Progress, worst_cost};
use crate::approximator::Approximator;
use crate::foundation::compute::to_vec;
use crate::foundation::error::{Error, Result};
use crate::iteration::closed_loop::{Disturbance, rollout};

/// The disturbance a simulation applies.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// `w = 0`.
    Zero,
    /// The controller's trained disturbance `w(x)` (a TPI run's).
    Trained,
    /// The worst signal the audit's search finds from each start.
    Worst,
    /// A signal of time: per step, `q` values (held over the step).
    Signal(Vec<Vec<f64>>),
}

/// One closed loop from one start: what it passed and what it paid.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The controller's label.
    pub label: String,
    /// The start `x0`.
    pub start: Vec<f64>,
    /// Times `0, dt, ..., T`.
    pub time: Vec<f64>,
    /// The state at each time.
    pub states: Vec<Vec<f64>>,
    /// The control at each time.
    pub controls: Vec<Vec<f64>>,
    /// The disturbance over the step from each time (the last repeats).
    pub disturbances: Vec<Vec<f64>>,
    /// `J = int [c - gamma^2 |w|^2] dt` over the horizon.
    pub cost: f64,
}

/// Roll `controller`'s loop out from each of `starts` under `input`, at
/// the horizon and step of `settings` (the audit's, at one step for every
/// controller); `progress` sees the worst-case search where it runs.
pub fn simulate(
    target: &AuditPlant,
    controller: &Controller,
    settings: &AuditSettings,
    starts: &[Vec<f64>],
    input: &Input,
    progress: &mut Progress,
) -> Result<Vec<Trace>> {
    let horizon = settings.horizon();
    let dims = target.plant.dims();
    let (rows, steps) = (starts.len(), horizon.steps);
    let compute = &target.compute;
    // Per step a `[rows, q]` signal, where the input is one.
    let signal: Option<Vec<Vec<f64>>> = match input {
        Input::Signal(values) => {
            check_signal(values, steps, dims.q)?;
            Some(
                (0..steps)
                    .map(|k| (0..rows).flat_map(|_| values[k].clone()).collect())
                    .collect(),
            )
        }
        Input::Worst => {
            let worst = worst_cost(target, controller, settings, starts, progress)?.signals;
            // `[rows][steps][q]` into per step `[rows, q]`.
            Some(
                (0..steps)
                    .map(|k| {
                        (0..rows)
                            .flat_map(|r| {
                                let at = (r * steps + k) * dims.q;
                                worst[at..at + dims.q].to_vec()
                            })
                            .collect()
                    })
                    .collect(),
            )
        }
        Input::Zero | Input::Trained => None,
    };
    let trained = match input {
        Input::Trained => Some(
            controller
                .disturbance
                .as_ref()
                .ok_or_else(|| {
                    Error::input(format!(
                        "--disturbance trained: `{}` has no trained disturbance (only a TPI run has one); use zero, worst, formula:EXPR or a file",
                        controller.label
                    ))
                })?
                .valid(),
        ),
        _ => None,
    };
    let tensors: Vec<Tensor<2>> = signal
        .iter()
        .flatten()
        .map(|w| compute.tensor(w.clone(), rows, dims.q))
        .collect();
    let disturbance = match (&trained, input) {
        (Some(policy), _) => Disturbance::Feedback(policy),
        (None, Input::Zero) => Disturbance::Zero,
        _ => Disturbance::Signal(&tensors),
    };
    let law = controller.law.valid();
    let x0 = compute.tensor(starts.concat(), rows, dims.n);
    let totals = rollout(target.plant.as_ref(), &law, x0, &disturbance, horizon);
    let cost = to_vec(totals.j);
    // Every time's state, control and disturbance, in one batch each.
    let all = Tensor::cat(totals.states, 0);
    let states = to_vec(all.clone());
    let controls = to_vec(law.control(all.clone()));
    let disturbances = match (&trained, &signal) {
        (Some(policy), _) => to_vec(policy.forward(all)),
        (None, Some(signal)) => {
            let mut w: Vec<f64> = signal.concat();
            w.extend_from_slice(&signal[steps - 1]);
            w
        }
        (None, None) => vec![0.0; (steps + 1) * rows * dims.q],
    };
    let at = |values: &[f64], width: usize, r: usize| -> Vec<Vec<f64>> {
        (0..=steps)
            .map(|k| {
                let from = (k * rows + r) * width;
                values[from..from + width].to_vec()
            })
            .collect()
    };
    let traces: Vec<Trace> = (0..rows)
        .map(|r| Trace {
            label: controller.label.clone(),
            start: starts[r].clone(),
            time: (0..=steps).map(|k| k as f64 * horizon.dt).collect(),
            states: at(&states, dims.n, r),
            controls: at(&controls, dims.m, r),
            disturbances: at(&disturbances, dims.q, r),
            cost: cost[r],
        })
        .collect();
    if let Some(r) = traces.iter().position(|t| !t.cost.is_finite()) {
        return Err(Error::input(format!(
            "`{}` under {}: the closed loop is not finite from x0 = {:?} within {} s",
            target.experiment.name,
            controller.label,
            starts[r],
            horizon.time()
        )));
    }
    Ok(traces)
}

/// A signal of `steps` rows of `q` values.
fn check_signal(values: &[Vec<f64>], steps: usize, q: usize) -> Result<()> {
    if values.len() != steps {
        return Err(Error::input(format!(
            "--disturbance: the signal has {} steps, the horizon {steps}",
            values.len()
        )));
    }
    match values.iter().position(|w| w.len() != q) {
        Some(k) => Err(Error::input(format!(
            "--disturbance: step {k} has {} values, the plant has {q} disturbances",
            values[k].len()
        ))),
        None => Ok(()),
    }
}
