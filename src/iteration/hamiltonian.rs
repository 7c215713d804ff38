//! The approximate Hamiltonian of the HJI equation (paper eq. 23),
//! `H(x) = l(x, u(x), w(x)) + dV/dx(x) . F(x, u(x), w(x))`, on a batch.
//!
//! Two forms with the same value. The value phase needs the gradient in omega,
//! so `dV/dx . F` comes from the value's tangent (docs/design.md, "The tangent:
//! `dV/dx . xdot` without a double backward"). The policy phase holds omega
//! fixed, so `dV/dx` is a constant computed without autodiff and the backward
//! reaches theta and eta through `F` and `l` only. [`Players`] says how that
//! backward goes on into the two networks: in one pass, or in one per network,
//! seeded where `H` takes `u` and `w`.

use burn::tensor::{Gradients, Tensor};

use crate::approximator::ValueFunction;
use crate::problem::plant::Plant;

/// `H` `[N, 1]` with `dV/dx . F` by tangent propagation through the value.
pub fn with_tangent(
    plant: &dyn Plant,
    value: &impl ValueFunction,
    x: Tensor<2>,
    u: Tensor<2>,
    w: Tensor<2>,
) -> Tensor<2> {
    with_tangent_and_utility(plant, value, x, u, w).0
}

/// [`with_tangent`]'s `H` and its utility `l` `[N, 1]` (the run's diagnostics
/// hold one against the other).
pub fn with_tangent_and_utility(
    plant: &dyn Plant,
    value: &impl ValueFunction,
    x: Tensor<2>,
    u: Tensor<2>,
    w: Tensor<2>,
) -> (Tensor<2>, Tensor<2>) {
    let (xdot, utility) = plant.terms(x.clone(), u, w);
    (utility.clone() + value.time_derivative(x, xdot), utility)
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

/// `u(x)` and `w(x)` with their networks' graphs, as the policy phase's `H`
/// takes them, and the way the backward of `mean(H)` reaches the networks.
// One of these (and of `PlayerGradients`) exists per iteration, moved twice:
// the variants' sizes (a tensor handle is 256 bytes) do not matter.
#[allow(clippy::large_enum_variant)]
pub enum Players {
    /// `H` takes them as they are: the backward of `mean(H)` runs on through
    /// both networks.
    Joined {
        /// `u(x)`.
        u: Tensor<2>,
        /// `w(x)` (through the gradient reversal, for TPI).
        w: Tensor<2>,
    },
    /// `H` takes leaves with the same values, where the backward of `mean(H)`
    /// stops; each network then has a backward of its own, seeded with
    /// `dH/du` or `-dH/dw`, which can run beside the other's.
    Seeded {
        /// `u(x)`.
        u: Tensor<2>,
        /// `w(x)`.
        w: Tensor<2>,
        /// `u`'s values, a leaf.
        u_leaf: Tensor<2>,
        /// `w`'s values, a leaf.
        w_leaf: Tensor<2>,
    },
}

/// What the backward of `mean(H)` gives the two networks.
#[allow(clippy::large_enum_variant)]
pub enum PlayerGradients {
    /// The gradients of both networks' parameters (descent for theta, ascent
    /// for eta).
    Joined(Gradients),
    /// A backward each to run: the control's, the disturbance's.
    Seeded(SeededBackward, SeededBackward),
}

/// A network's output and the gradient of its loss in it.
pub struct SeededBackward {
    output: Tensor<2>,
    gradient: Tensor<2>,
}

impl SeededBackward {
    /// The backward from the output: the network's parameters' gradients.
    /// They are those of the joined backward to the bit: the seed enters as
    /// a product with the gradient of a sum, which is one.
    pub fn backward(self) -> Gradients {
        (self.output * self.gradient).sum().backward()
    }
}

impl Players {
    /// TPI's, with one backward through everything: `w` passes the gradient
    /// reversal, so that backward gives the disturbance its ascent.
    pub fn joined(u: Tensor<2>, w: Tensor<2>) -> Self {
        Players::Joined {
            u,
            w: reverse_gradient(w),
        }
    }

    /// DGPI's: `w` is a constant and only the control learns.
    pub fn control_only(u: Tensor<2>, w: Tensor<2>) -> Self {
        Players::Joined { u, w }
    }

    /// TPI's, with a backward per network (the disturbance's seed negated,
    /// for its ascent).
    pub fn seeded(u: Tensor<2>, w: Tensor<2>) -> Self {
        let leaf = |t: &Tensor<2>| t.clone().detach().require_grad();
        Players::Seeded {
            u_leaf: leaf(&u),
            w_leaf: leaf(&w),
            u,
            w,
        }
    }

    /// `u` and `w` as `H` takes them.
    pub fn inputs(&self) -> (Tensor<2>, Tensor<2>) {
        match self {
            Players::Joined { u, w } => (u.clone(), w.clone()),
            Players::Seeded { u_leaf, w_leaf, .. } => (u_leaf.clone(), w_leaf.clone()),
        }
    }

    /// What `grads`, the backward of `mean(H)` on [`inputs`](Self::inputs),
    /// gives the networks.
    pub fn gradients(self, mut grads: Gradients) -> PlayerGradients {
        match self {
            Players::Joined { .. } => PlayerGradients::Joined(grads),
            Players::Seeded {
                u,
                w,
                u_leaf,
                w_leaf,
            } => {
                let mut seed = |leaf: Tensor<2>| {
                    leaf.grad_remove(&mut grads)
                        .expect("H's backward reaches its inputs")
                };
                let (seed_u, seed_w) = (seed(u_leaf), seed(w_leaf));
                PlayerGradients::Seeded(
                    SeededBackward {
                        output: u,
                        gradient: seed_u,
                    },
                    SeededBackward {
                        output: w,
                        gradient: seed_w.neg(),
                    },
                )
            }
        }
    }
}
