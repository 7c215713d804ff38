//! The Riccati value prior (docs/design.md section 6):
//! `V(x) = q(x) (offset + s(x))`, `q(x) = e' P e`, `e = x - x_e`, with `P` the
//! Riccati solution of the plant linearised at its operating point `x_e` and
//! `s` a softplus network. `V(x_e) = 0` whatever the network, and `V` grows
//! at least like `offset q` away from it, so leaving the bounds costs at least
//! that (it can still look cheaper than staying where the network makes `V`
//! fall towards an exit: README, "Where the paper's recipe fails").
//!
//! Tangent: `Vdot = q sdot + (offset + s) 2 e' P xdot`; gradient:
//! `dV/dx = q ds/dx + (offset + s) 2 P e`.

use burn::module::Module;
use burn::tensor::Tensor;

use super::{Approximator, Mlp, ValueFunction};
use crate::compute::{Compute, to_vec};
use serde::{Deserialize, Serialize};

/// A value network's prior: `V = q(x) (offset + s(x))` with
/// `q = (x - x_e)' P (x - x_e)` around the plant's operating point `x_e` and
/// `s` the network (docs/design.md section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PriorConfig {
    /// `V = s(x)`, the paper's plain network.
    None,
    /// `P` from the game Riccati equation of the plant linearised at its
    /// operating point (the plain Riccati equation for DGPI), or given.
    Riccati {
        /// How the network scales `q`.
        #[serde(default)]
        form: PriorForm,
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
}

/// How the value network scales the prior's quadratic `q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PriorForm {
    /// `V = q (1 + softplus(z))`: `V >= q`, `V = 1.69 q` at zero initialisation.
    #[default]
    OnePlus,
    /// `V = q softplus(z + ln(e - 1))`: `V = q` at zero initialisation.
    Unit,
}

impl PriorForm {
    /// `(offset, shift)` of `V = q (offset + softplus(z + shift))`.
    pub fn constants(self) -> (f64, f64) {
        match self {
            PriorForm::OnePlus => (1.0, 0.0),
            PriorForm::Unit => (0.0, (std::f64::consts::E - 1.0).ln()),
        }
    }
}

/// A value network on top of the Riccati quadratic.
#[derive(Module, Debug)]
pub struct PriorValue {
    /// The network `s`.
    pub network: Mlp,
    /// `P` `[n, n]`, symmetric.
    #[module(skip)]
    p: Tensor<2>,
    /// `x_e` `[1, n]`.
    #[module(skip)]
    state: Tensor<2>,
    /// `offset` of `V = q (offset + s)`.
    #[module(skip)]
    offset: f64,
}

/// The prior's constants on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct PriorValues {
    /// `P`, row-major `[n, n]`.
    pub p: Vec<f64>,
    /// The operating point `x_e`.
    pub state: Vec<f64>,
    /// `offset` of `V = q (offset + s)`.
    pub offset: f64,
}

impl PriorValue {
    /// `V = q (offset + s)` around `state` with `P` (row-major).
    pub fn new(network: Mlp, values: PriorValues, compute: &Compute) -> Self {
        let n = values.state.len();
        Self {
            network,
            p: compute.tensor(values.p, n, n),
            state: compute.tensor(values.state, 1, n),
            offset: values.offset,
        }
    }

    /// The constants on the host (for export).
    pub fn values(&self) -> PriorValues {
        PriorValues {
            p: to_vec(self.p.clone()),
            state: to_vec(self.state.clone()),
            offset: self.offset,
        }
    }

    /// `e = x - x_e` and `P e` (rows).
    fn deviation(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let e = x - self.state.clone();
        let pe = e.clone().matmul(self.p.clone());
        (e, pe)
    }
}

impl Approximator for PriorValue {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let (e, pe) = self.deviation(x.clone());
        (e * pe).sum_dim(1) * (self.network.forward(x) + self.offset)
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let qdot = (pe * xdot.clone()).sum_dim(1) * 2.0;
        let (s, sdot) = self.network.forward_tangent(x, xdot);
        let level = s + self.offset;
        (q.clone() * level.clone(), q * sdot + level * qdot)
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        None
    }
}

impl ValueFunction for PriorValue {
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let (s, ds) = self.network.value_and_input_gradient(x);
        ds * q + pe * ((s + self.offset) * 2.0)
    }
}

/// `(P + R P R) / 2`: `P` made exactly invariant under a mirror `R` (the
/// Riccati solution of a mirror-symmetric plant is, up to rounding).
pub fn symmetrised(p: &[f64], mirror: &[f64]) -> Vec<f64> {
    let n = mirror.len();
    (0..n * n)
        .map(|k| {
            let (i, j) = (k / n, k % n);
            0.5 * (p[k] + mirror[i] * p[k] * mirror[j])
        })
        .collect()
}
