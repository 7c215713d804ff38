//! The Riccati value prior (docs/design.md section 6):
//! `V(x) = q(x) g(s(x))`, `q(x) = e' P e`, `e = x - x_e`, with `P` the
//! Riccati solution of the plant linearised at its operating point `x_e`
//! and `s` the network. `V(x_e) = 0` whatever the network. The form says
//! how the network moves the level, with the scale `c` (given, or
//! calibrated to the cost the linearisation's controller pays:
//! `structure.rs`): `g = c (1 + s)` with a softplus `s` (`V >= c q`, a
//! floor at `s = 0` that the vehicle's value sits on: docs/results.md),
//! `g = f + c s` (a floor `f q` below `c q`), or `g = c exp(s)` with a
//! linear `s`, free to move the level both ways.
//!
//! Tangent: `Vdot = q g'(s) sdot + g 2 e' P xdot`;
//! gradient `dV/dx = q g'(s) ds/dx + g 2 P e`.

use burn::module::Module;
use burn::tensor::Tensor;

use super::{Approximator, Mlp, ValueFunction};
use crate::compute::{Compute, to_vec};
use serde::{Deserialize, Serialize};

/// A value network's prior: `V = q(x) g(s(x))` with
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
        /// `c`: a number (default 1), or `"calibrated"`: the cost the
        /// linearisation's saturated controller pays from the initial states
        /// over `sum q` there.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        scale: Option<PriorScale>,
        /// The `unit` form's floor `f`, in `[0, c)`: `V = q (f + c
        /// softplus(z + shift))`, `V = c q` at the start and never below
        /// `f q` (default 0; 1 keeps the linearisation's `q` as the floor).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        floor: Option<f64>,
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
    /// `V = q exp(z(x) - z(x_e))`, with the game Riccati `P` of the
    /// linearisation (or given): the Hessian at `x_e` is `2 P` whatever the
    /// network's weights (docs/design.md section 20). No scale.
    Anchored {
        /// `P` itself, n x n symmetric (default: solved from the linearisation).
        #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
        p: Option<Vec<Vec<f64>>>,
    },
}

/// The prior's scale `c` as written: a number or `"calibrated"`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PriorScale {
    /// `c` itself.
    Given(f64),
    /// A word; `"calibrated"` is the only one (checked by validation).
    Named(String),
}

impl<'de> Deserialize<'de> for PriorScale {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = PriorScale;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a positive number or \"{CALIBRATED}\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<PriorScale, E> {
                Ok(PriorScale::Given(v as f64))
            }
            fn visit_str<E>(self, v: &str) -> Result<PriorScale, E> {
                Ok(PriorScale::Named(v.to_string()))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// The word that asks for a calibrated scale.
pub const CALIBRATED: &str = "calibrated";

/// `c` as a run resolves it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// Given.
    Given(f64),
    /// From a rollout of the linearisation's controller.
    Calibrated,
}

impl PriorScale {
    /// The scale a file asks for, `None` (absent) meaning the default.
    pub fn resolve(scale: Option<&PriorScale>) -> Scale {
        match scale {
            None => DEFAULT_SCALE,
            Some(PriorScale::Given(c)) => Scale::Given(*c),
            Some(PriorScale::Named(_)) => Scale::Calibrated,
        }
    }
}

/// The scale of a prior that leaves `scale` out.
pub const DEFAULT_SCALE: Scale = Scale::Given(1.0);

/// What a run's prior is made of: the form, `P` if given, the scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorSettings<'a> {
    /// `h`.
    pub form: PriorForm,
    /// `P` as given.
    pub p: Option<&'a Vec<Vec<f64>>>,
    /// `c`.
    pub scale: Scale,
    /// The unit form's floor.
    pub floor: f64,
}

/// How the value network scales the prior's quadratic `q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PriorForm {
    /// `V = c q (1 + softplus(z))`: `V >= c q`, `V = 1.69 c q` at zero
    /// initialisation; `softplus` is flat towards its floor `V = c q`.
    #[default]
    OnePlus,
    /// `V = q (f + c softplus(z + shift))`, `c softplus(shift) = c - f`:
    /// `V = c q` at zero initialisation, never below `f q`.
    Unit,
    /// `V = c q exp(z)` with a linear head: `V = c q` at zero
    /// initialisation, and the level moves both ways at the same rate.
    Exp,
    /// `V = q exp(z(x) - z(x_e))` with a linear head (`kind = "anchored"`,
    /// not a `form` of its own): the Hessian at `x_e` is `2 P` whatever the
    /// weights (docs/design.md section 20), so the greedy law of `V` is the
    /// Riccati controller there; `V = q` at zero initialisation. No scale:
    /// one would multiply the local gain.
    #[serde(skip)]
    Anchored,
}

impl PriorForm {
    /// The shift of the network's output bias at initialisation, so that
    /// `V = c q` (one-plus: `1.69 c q`, `1 + softplus(0)`), for the unit
    /// form's floor `f < c`.
    pub fn shift(self, scale: f64, floor: f64) -> f64 {
        match self {
            PriorForm::OnePlus | PriorForm::Exp | PriorForm::Anchored => 0.0,
            PriorForm::Unit => (1.0 - floor / scale).exp_m1().ln(),
        }
    }

    /// The head the network must have under this form.
    pub fn head(self) -> super::Head {
        match self {
            PriorForm::OnePlus | PriorForm::Unit => super::Head::Softplus,
            PriorForm::Exp | PriorForm::Anchored => super::Head::Linear,
        }
    }

    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            PriorForm::OnePlus => "one-plus",
            PriorForm::Unit => "unit",
            PriorForm::Exp => "exp",
            PriorForm::Anchored => "anchored",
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
    /// `c`.
    #[module(skip)]
    scale: f64,
    /// `h`.
    #[module(skip)]
    form: PriorForm,
    /// The unit form's floor.
    #[module(skip)]
    floor: f64,
}

/// The prior's constants on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct PriorValues {
    /// `P`, row-major `[n, n]`.
    pub p: Vec<f64>,
    /// The operating point `x_e`.
    pub state: Vec<f64>,
    /// `c`.
    pub scale: f64,
    /// `h`.
    pub form: PriorForm,
    /// The unit form's floor.
    pub floor: f64,
}

impl PriorValue {
    /// `V = q g(s)` around `state` with `P` (row-major).
    pub fn new(network: Mlp, values: PriorValues, compute: &Compute) -> Self {
        let n = values.state.len();
        Self {
            network,
            p: compute.tensor(values.p, n, n),
            state: compute.tensor(values.state, 1, n),
            scale: values.scale,
            form: values.form,
            floor: values.floor,
        }
    }

    /// The constants on the host (for export).
    pub fn values(&self) -> PriorValues {
        PriorValues {
            p: to_vec(self.p.clone()),
            state: to_vec(self.state.clone()),
            scale: self.scale,
            form: self.form,
            floor: self.floor,
        }
    }

    /// `g(s)` of the form and its slope `g'(s)`.
    fn level(&self, s: Tensor<2>) -> (Tensor<2>, Slope) {
        let c = self.scale;
        match self.form {
            PriorForm::OnePlus => (s * c + c, Slope::Constant(c)),
            PriorForm::Unit => (s * c + self.floor, Slope::Constant(c)),
            PriorForm::Exp | PriorForm::Anchored => {
                let g = s.exp() * c;
                (g.clone(), Slope::Rows(g))
            }
        }
    }

    /// The anchored form's rows: `[x; x_e]`, and how many of them are `x`.
    fn with_anchor(&self, x: Tensor<2>) -> (Tensor<2>, Option<usize>) {
        match self.form {
            PriorForm::Anchored => {
                let rows = x.dims()[0];
                (Tensor::cat(vec![x, self.state.clone()], 0), Some(rows))
            }
            _ => (x, None),
        }
    }

    /// The first `rows` rows less the last (`z(x) - z(x_e)`), where anchored.
    fn anchored(t: Tensor<2>, rows: Option<usize>) -> Tensor<2> {
        match rows {
            Some(n) => t.clone().narrow(0, 0, n) - t.narrow(0, n, 1),
            None => t,
        }
    }

    /// The first `rows` rows, where anchored.
    fn head_rows(t: Tensor<2>, rows: Option<usize>) -> Tensor<2> {
        match rows {
            Some(n) => t.narrow(0, 0, n),
            None => t,
        }
    }

    /// The network's `s` at `x` (`z(x) - z(x_e)` where anchored).
    fn network_forward(&self, x: Tensor<2>) -> Tensor<2> {
        let (x, rows) = self.with_anchor(x);
        Self::anchored(self.network.forward(x), rows)
    }

    /// `s` and its tangent `sdot` along `xdot`.
    fn network_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (x, rows) = self.with_anchor(x);
        let xdot = match rows {
            Some(_) => Tensor::cat(vec![xdot, self.state.zeros_like()], 0),
            None => xdot,
        };
        let (s, sdot) = self.network.forward_tangent(x, xdot);
        (Self::anchored(s, rows), Self::head_rows(sdot, rows))
    }

    /// `s` and `ds/dx`.
    fn network_gradient(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (x, rows) = self.with_anchor(x);
        let (s, ds) = self.network.value_and_input_gradient(x);
        (Self::anchored(s, rows), Self::head_rows(ds, rows))
    }

    /// `dV/dx` `[N, n]` with the run's diagnostics of the level: the mean
    /// of the network's output `s` and `sum c q / sum V`, the scaled
    /// quadratic's share of `V` over the rows.
    pub fn gradient_and_levels(&self, x: Tensor<2>) -> (Tensor<2>, [Tensor<1>; 2]) {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let (s, ds) = self.network_gradient(x);
        let (g, slope) = self.level(s.clone());
        let share = (q.clone().sum() * self.scale) / (q.clone() * g.clone()).sum();
        let gradient = ds * slope.times(q) + pe * (g * 2.0);
        (gradient, [s.mean(), share])
    }

    /// `e = x - x_e` and `P e` (rows).
    fn deviation(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let e = x - self.state.clone();
        let pe = e.clone().matmul(self.p.clone());
        (e, pe)
    }
}

/// `g'(s)`: a constant, or one per row.
// Made and used once per call: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
enum Slope {
    Constant(f64),
    Rows(Tensor<2>),
}

impl Slope {
    fn times(self, t: Tensor<2>) -> Tensor<2> {
        match self {
            Slope::Constant(c) => t * c,
            Slope::Rows(r) => t * r,
        }
    }
}

impl Approximator for PriorValue {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let (e, pe) = self.deviation(x.clone());
        (e * pe).sum_dim(1) * self.level(self.network_forward(x)).0
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let qdot = (pe * xdot.clone()).sum_dim(1) * 2.0;
        let (s, sdot) = self.network_tangent(x, xdot);
        let (g, slope) = self.level(s);
        (q.clone() * g.clone(), slope.times(q * sdot) + g * qdot)
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        None
    }
}

impl ValueFunction for PriorValue {
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let (s, ds) = self.network_gradient(x);
        let (g, slope) = self.level(s);
        ds * slope.times(q) + pe * (g * 2.0)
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
