//! The approximate Hamiltonian of the HJI equation (paper eq. 23),
//! `H(x) = l(x, u(x), w(x)) + dV/dx(x) . F(x, u(x), w(x))`, on a batch.
//!
//! Two forms with the same value. The value phase needs the gradient in omega,
//! so `dV/dx . F` comes from the value's tangent (DESIGN.md section 2). The
//! policy phase holds omega fixed, so `dV/dx` is a constant computed without
//! autodiff and the backward reaches theta and eta through `F` and `l` only.

use burn::tensor::Tensor;

use crate::approximator::ValueFunction;
use crate::plant::Plant;

/// `H` `[N, 1]` with `dV/dx . F` by tangent propagation through the value.
pub fn with_tangent(
    plant: &dyn Plant,
    value: &impl ValueFunction,
    x: Tensor<2>,
    u: Tensor<2>,
    w: Tensor<2>,
) -> Tensor<2> {
    let (xdot, utility) = plant.terms(x.clone(), u, w);
    utility + value.time_derivative(x, xdot)
}

/// `H` `[N, 1]` with a given value gradient `dV/dx` `[N, n]`.
pub fn with_gradient(
    plant: &dyn Plant,
    value_gradient: Tensor<2>,
    x: Tensor<2>,
    u: Tensor<2>,
    w: Tensor<2>,
) -> Tensor<2> {
    PolicyTerms::new(plant, x, u, w).with_gradient(value_gradient)
}

/// The parts of `H` that do not depend on the value, `F(x, u, w)` and
/// `l(x, u, w)`, so that the policy phase can compute them (with their graph)
/// while the value takes its step.
pub struct PolicyTerms {
    dynamics: Tensor<2>,
    utility: Tensor<2>,
}

impl PolicyTerms {
    /// `F` and `l` on a batch.
    pub fn new(plant: &dyn Plant, x: Tensor<2>, u: Tensor<2>, w: Tensor<2>) -> Self {
        let (dynamics, utility) = plant.terms(x, u, w);
        Self { dynamics, utility }
    }

    /// `H` `[N, 1]` with the value gradient `dV/dx` `[N, n]`.
    pub fn with_gradient(self, value_gradient: Tensor<2>) -> Tensor<2> {
        self.utility + (value_gradient * self.dynamics).sum_dim(1)
    }
}

/// The same values with the gradient negated: the disturbance maximises `H`,
/// so passing `w` through this lets one backward of `mean(H)` give descent
/// directions for the policy and the disturbance at once.
pub fn reverse_gradient(w: Tensor<2>) -> Tensor<2> {
    // 2w - w is exact in floating point (Sterbenz), so the forward value is w.
    w.clone().detach() * 2.0 - w
}
