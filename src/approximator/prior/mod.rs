//! The Riccati value prior (docs/design.md, "The Riccati value prior"):
//! `V(x) = q(x) g(s(x))`, `q(x) = e' P e`, `e = x - x_e`, with `P` the
//! Riccati solution of the plant linearised at its operating point `x_e`
//! and `s` the network. `V(x_e) = 0` whatever the network. The form says
//! how the network moves the level, with the scale `c` (given, or
//! calibrated to the cost the linearisation's controller pays:
//! `structure.rs`); each form is a file of `form/`.
//!
//! Tangent: `Vdot = q g'(s) sdot + g 2 e' P xdot`;
//! gradient `dV/dx = q g'(s) ds/dx + g 2 P e`.

mod form;
mod settings;

pub use form::{Algebra, Constants, PriorForm, Slope};
pub use settings::{CALIBRATED, PriorConfig, PriorScale, PriorSettings, Scale, validate_scale};

use burn::module::Module;
use burn::tensor::Tensor;

use super::{Approximator, Head, Levels, Mlp, ValueFunction};
use crate::foundation::compute::{Compute, to_vec};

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
    fn level(&self, s: Tensor<2>) -> (Tensor<2>, Slope<Tensor<2>>) {
        let constants = Constants {
            scale: self.scale,
            floor: self.floor,
        };
        self.form.level(&mut Tensors, &s, constants)
    }

    /// An anchored form's rows: `[x; x_e]`, and how many of them are `x`.
    fn with_anchor(&self, x: Tensor<2>) -> (Tensor<2>, Option<usize>) {
        if self.form.anchored() {
            let rows = x.dims()[0];
            (Tensor::cat(vec![x, self.state.clone()], 0), Some(rows))
        } else {
            (x, None)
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
    /// of the network's output `s`, `sum c q / sum V`, the scaled
    /// quadratic's share of `V` over the rows, and, for a form with a floor
    /// (`one-plus`, `unit`: a softplus head), the share of rows pressed
    /// against it.
    pub fn gradient_and_levels(&self, x: Tensor<2>) -> (Tensor<2>, Levels) {
        let (e, pe) = self.deviation(x.clone());
        let q = (e * pe.clone()).sum_dim(1);
        let (s, ds) = self.network_gradient(x);
        let (g, slope) = self.level(s.clone());
        let share = (q.clone().sum() * self.scale) / (q.clone() * g.clone()).sum();
        let gradient = ds * times(slope, q) + pe * (g * 2.0);
        let floor = (self.form.head() == Head::Softplus)
            .then(|| s.clone().lower_elem(AT_FLOOR).float().mean());
        (
            gradient,
            Levels {
                level: s.mean(),
                share,
                floor,
            },
        )
    }

    /// `e = x - x_e` and `P e` (rows).
    fn deviation(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let e = x - self.state.clone();
        let pe = e.clone().matmul(self.p.clone());
        (e, pe)
    }
}

/// The network's output `s` under which a softplus-headed form counts as
/// at its floor (`V = g(0) q`): `softplus(z) < 1e-3` is where the head's
/// slope `sigmoid(z)` is below 1e-3 too, so the value barely moves with
/// the weights there.
pub const AT_FLOOR: f64 = 1e-3;

/// A form's level on burn's tensors.
struct Tensors;

impl Algebra for Tensors {
    type Rows = Tensor<2>;
    fn scaled(&mut self, a: &Tensor<2>, c: f64) -> Tensor<2> {
        a.clone() * c
    }
    fn shifted(&mut self, a: &Tensor<2>, c: f64) -> Tensor<2> {
        a.clone() + c
    }
    fn exp(&mut self, a: &Tensor<2>) -> Tensor<2> {
        a.clone().exp()
    }
}

/// `g'(s) t`.
fn times(slope: Slope<Tensor<2>>, t: Tensor<2>) -> Tensor<2> {
    match slope {
        Slope::Constant(c) => t * c,
        Slope::Rows(r) => t * r,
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
        (q.clone() * g.clone(), times(slope, q * sdot) + g * qdot)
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
        ds * times(slope, q) + pe * (g * 2.0)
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
