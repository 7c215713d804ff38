//! The control laws a closed loop runs: a network policy, a linear feedback
//! (the linearisation's game controller), formulas, and the greedy law of a
//! value. Each is a batch function `x -> u` that autodiff passes through,
//! its own weights fixed.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::Tensor;
use nalgebra::DMatrix;

use crate::approximator::{Approximator, Greedy, GreedyConfig, NotAffine, Policy, Value};
use crate::foundation::compute::Compute;
use crate::problem::plant::{FormulaLaw, Plant};

/// `u = sat(u_e + K (x - x_e))`, `sat(v) = s tanh(v / s)` per control where
/// the policy's head is a scaled `tanh`.
#[derive(Debug, Clone)]
pub struct LinearFeedback {
    /// `K`, m x n.
    pub gain: DMatrix<f64>,
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// The saturation levels `s`, where the policy saturates.
    pub saturation: Option<Vec<f64>>,
    k_t: Tensor<2>,
    x_e: Tensor<2>,
    u_e: Tensor<2>,
    scale: Option<Tensor<2>>,
}

impl LinearFeedback {
    /// `u = sat(u_e + K (x - x_e))` on `compute`.
    pub fn new(
        gain: DMatrix<f64>,
        state: &[f64],
        control: Vec<f64>,
        saturation: Option<Vec<f64>>,
        compute: &Compute,
    ) -> Self {
        let (m, n) = gain.shape();
        // nalgebra stores K column by column: that is K' [n, m] row by row.
        let k_t = compute.tensor(gain.as_slice().to_vec(), n, m);
        Self {
            x_e: compute.tensor(state.to_vec(), 1, n),
            u_e: compute.tensor(control.clone(), 1, m),
            scale: saturation.as_ref().map(|s| compute.tensor(s.clone(), 1, m)),
            k_t,
            gain,
            state: state.to_vec(),
            control,
            saturation,
        }
    }

    /// The feedback on a batch `[N, n]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let v = (x - self.x_e.clone()).matmul(self.k_t.clone()) + self.u_e.clone();
        match &self.scale {
            Some(s) => (v / s.clone()).tanh() * s.clone(),
            None => v,
        }
    }
}

/// The control law itself.
// One per audited controller, so the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Law {
    /// A trained policy, its weights fixed.
    Policy(Policy),
    /// The linearisation's game controller.
    Riccati(LinearFeedback),
    /// Formulas.
    Formula(FormulaLaw),
    /// The greedy law of a value against the plant's model.
    Greedy(GreedyLaw),
}

/// `u = sat(u_e - R^-1 B(x)' dV/dx / 2)` of a value (docs/design.md, "The greedy law"), with the
/// model plant whose `B(x)` it reads: the experiment's own, which need not
/// be the plant the loop drives (the tracking evaluation drives the `full`
/// vehicle, the law knows the training's `small-angle`).
#[derive(Clone)]
pub struct GreedyLaw {
    /// The value `V(x)`.
    pub value: Value,
    /// The law's constants.
    pub greedy: Greedy,
    /// The plant whose `B(x)` the law reads.
    pub model: Arc<dyn Plant>,
}

impl std::fmt::Debug for GreedyLaw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GreedyLaw")
            .field("value", &self.value)
            .field("greedy", &self.greedy)
            .finish_non_exhaustive()
    }
}

impl GreedyLaw {
    /// The greedy law of `value` (its weights fixed) against `model`;
    /// [`NotAffine`] for the tanh form where the model is not affine in its
    /// inputs.
    pub fn new(
        model: Arc<dyn Plant>,
        config: &GreedyConfig,
        value: Value,
        compute: &Compute,
    ) -> Result<Self, NotAffine> {
        let greedy = Greedy::new(config, model.as_ref(), compute)?;
        Ok(Self {
            value: value.no_grad(),
            greedy,
            model,
        })
    }

    /// The law at `x` `[N, n]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.greedy.law(self.model.as_ref(), &self.value, x)
    }
}

impl Law {
    /// The same law with its weights fixed (no weight gradients in a
    /// backward through it).
    pub fn no_grad(self) -> Law {
        match self {
            Law::Policy(p) => Law::Policy(p.no_grad().with_fixed_weights()),
            Law::Greedy(g) => Law::Greedy(GreedyLaw {
                value: g.value.no_grad(),
                ..g
            }),
            other => other,
        }
    }

    /// The same law for tensors without autodiff (a network's weights moved
    /// off the autodiff device).
    pub fn valid(&self) -> Law {
        match self {
            Law::Policy(p) => Law::Policy(p.valid().with_fixed_weights()),
            Law::Greedy(g) => Law::Greedy(GreedyLaw {
                value: g.value.valid(),
                ..g.clone()
            }),
            other => other.clone(),
        }
    }

    /// `u(x)` on a batch `[N, n]`.
    pub fn control(&self, x: Tensor<2>) -> Tensor<2> {
        match self {
            Law::Policy(p) => p.forward(x),
            Law::Riccati(k) => k.forward(x),
            Law::Formula(f) => f.forward(x),
            Law::Greedy(g) => g.forward(x),
        }
    }
}
