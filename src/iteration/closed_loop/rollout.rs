//! The closed loop `xdot = F(x, u(x), w)` rolled out over a horizon as burn
//! tensor operations on a batch, so one backward gives the gradient of the
//! accumulated cost with respect to every step's disturbance (docs/design.md,
//! "The audit: the controller against its worst disturbance"). `w` is held over
//! each step of the integrator: explicit Euler as in training, or classical RK4
//! with the cost integrated as an extra state.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::law::{Law, LinearFeedback};
use crate::approximator::{Approximator, Policy};
use crate::problem::plant::Plant;

/// How the closed loop is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Explicit Euler, as the state set steps in training.
    Euler,
    /// Classical fourth-order Runge-Kutta.
    Rk4,
}

/// Step, number of steps and integrator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Horizon {
    /// Step (s); the disturbance is constant over each.
    pub dt: f64,
    /// Steps.
    pub steps: usize,
    /// Integrator.
    pub integrator: Integrator,
}

impl Horizon {
    /// The simulated time, `steps * dt`.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }
}

/// The disturbance the rollout applies.
pub enum Disturbance<'a> {
    /// One `[B, q]` tensor per step.
    Signal(&'a [Tensor<2>]),
    /// A trained disturbance policy `w(x)`.
    Feedback(&'a Policy),
    /// `w(x)` on the rows where the `[B, 1]` mask is 1, zero where it is 0
    /// (two rollouts in one batch: the value check's).
    Masked(&'a Policy, &'a Tensor<2>),
    /// A linear feedback `w = L (x - x_e)` (the linearisation's worst case).
    Linear(&'a LinearFeedback),
    /// `w = 0`.
    Zero,
}

/// What a rollout accumulated and the states it passed. (A signal's
/// energy `int |w|^2 dt` is the host's sum: no tensor operation needs it.)
pub struct Totals {
    /// `J = int l dt = int [c - gamma^2 |w|^2] dt`, `[B, 1]`.
    pub j: Tensor<2>,
    /// The states at every step, `steps + 1` of them, detached.
    pub states: Vec<Tensor<2>>,
}

/// One evaluation of the closed loop's right-hand side: `(F, l)`.
fn stage(
    plant: &dyn Plant,
    law: &Law,
    x: Tensor<2>,
    w: &Disturbance,
    k: usize,
    zero: &Tensor<2>,
) -> (Tensor<2>, Tensor<2>) {
    let u = law.control(x.clone());
    let w = match w {
        Disturbance::Signal(signal) => signal[k].clone(),
        Disturbance::Feedback(policy) => policy.forward(x.clone()),
        Disturbance::Masked(policy, mask) => policy.forward(x.clone()) * (*mask).clone(),
        Disturbance::Linear(feedback) => feedback.forward(x.clone()),
        Disturbance::Zero => zero.clone(),
    };
    plant.terms(x, u, w)
}

/// One step of the integrator from `x` with the `k`-th signal value:
/// `(x_{k+1}, int l dt over the step)`.
pub fn step(
    plant: &dyn Plant,
    law: &Law,
    x: Tensor<2>,
    w: &Disturbance,
    k: usize,
    horizon: Horizon,
    zero_w: &Tensor<2>,
) -> (Tensor<2>, Tensor<2>) {
    let h = horizon.dt;
    let (f, l) = match horizon.integrator {
        Integrator::Euler => stage(plant, law, x.clone(), w, k, zero_w),
        Integrator::Rk4 => {
            let at = |x: Tensor<2>| stage(plant, law, x, w, k, zero_w);
            let (f1, l1) = at(x.clone());
            let (f2, l2) = at(x.clone() + f1.clone() * (h / 2.0));
            let (f3, l3) = at(x.clone() + f2.clone() * (h / 2.0));
            let (f4, l4) = at(x.clone() + f3.clone() * h);
            let mean = |a: Tensor<2>, b: Tensor<2>, c: Tensor<2>, d: Tensor<2>| {
                (a + (b + c) * 2.0 + d) * (1.0 / 6.0)
            };
            (mean(f1, f2, f3, f4), mean(l1, l2, l3, l4))
        }
    };
    (x + f * h, l * h)
}

/// The `[B, q]` zeros a rollout without a disturbance applies.
pub fn zero_disturbance(plant: &dyn Plant, x: &Tensor<2>) -> Tensor<2> {
    Tensor::zeros([x.dims()[0], plant.dims().q], (&x.device(), x.dtype()))
}

/// Roll the closed loop out from `x0` `[B, n]`.
pub fn rollout(
    plant: &dyn Plant,
    law: &Law,
    x0: Tensor<2>,
    w: &Disturbance,
    horizon: Horizon,
) -> Totals {
    let zero_w = zero_disturbance(plant, &x0);
    let mut j = Tensor::zeros([x0.dims()[0], 1], (&x0.device(), x0.dtype()));
    let mut x = x0;
    let mut states = Vec::with_capacity(horizon.steps + 1);
    states.push(x.clone().detach());
    for k in 0..horizon.steps {
        let (next, dj) = step(plant, law, x, w, k, horizon, &zero_w);
        j = j + dj;
        x = next;
        states.push(x.clone().detach());
    }
    Totals { j, states }
}
