//! The blended quadratic value (docs/design.md, "The blended value"):
//!
//!     V = c q + s (m - c q),  q = e' P e,  m = e' M e,  s = q / (q + q0),
//!
//! `e = x - x_e`, `P` the Riccati solution of the plant linearised at its
//! operating point, `c` the prior's scale and `M = F F'` learnt. Near
//! `x_e` (`q << q0`) it is `c q`, whose Hessian `2 c P` no weight moves (the
//! blend's term is of fourth order in `e`), so its greedy law is the
//! Riccati controller's shape there; away from it (`q >> q0`) it is the
//! learnt quadratic `m`, which can take the shape of the cost paid, unlike
//! `c q (1 + s)` (docs/results.md, "What the mechanisms bought"). `M = F F'`
//! keeps `V >= 0`, and with a mirror `R` the product is taken even,
//! `M_ij (1 + r_i r_j) / 2`. `F` starts at the Cholesky factor of `c P`,
//! so `V = c q` at the start.
//!
//! Gradient: `dV/dx = 2 c P e + s (2 M e - 2 c P e) + (m - c q) ds/dx`,
//! `ds/dx = 2 q0 P e / (q + q0)^2`.

use burn::module::{Module, Param};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::prior::validate_scale;
use super::{Approximator, PriorScale, PriorValues, ValueFunction};
use crate::foundation::compute::{Compute, to_vec};
use crate::foundation::validate::{Check, invalid, matrix};

/// `V = c q + s (m - c q)` with `M = F F'` learnt.
#[derive(Module, Debug)]
pub struct BlendValue {
    /// `F` `[n, n]`, `M = F F'` (public, like burn's own layers).
    pub factor: Param<Tensor<2>>,
    /// `P` `[n, n]`, symmetric.
    #[module(skip)]
    p: Tensor<2>,
    /// `x_e` `[1, n]`.
    #[module(skip)]
    state: Tensor<2>,
    /// `(1 + r_i r_j) / 2` `[n, n]`: the part of `M` a mirror keeps (ones
    /// without one).
    #[module(skip)]
    even: Tensor<2>,
    /// `c`.
    #[module(skip)]
    scale: f64,
    /// `q0`, the `q` at which the blend is half-way.
    #[module(skip)]
    width: f64,
}

/// The blended value's constants and its learnt matrix on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct BlendValues {
    /// `P`, row-major `[n, n]`.
    pub p: Vec<f64>,
    /// The operating point `x_e`.
    pub state: Vec<f64>,
    /// `c`.
    pub scale: f64,
    /// `q0`.
    pub width: f64,
    /// `M`, row-major `[n, n]`.
    pub m: Vec<f64>,
}

impl BlendValues {
    /// The start, `V = c q`: the prior's `P`, `x_e` and `c`, and `M = c P`.
    pub fn start(prior: &PriorValues, width: f64) -> Self {
        Self {
            p: prior.p.clone(),
            state: prior.state.clone(),
            scale: prior.scale,
            width,
            m: prior.p.iter().map(|p| p * prior.scale).collect(),
        }
    }
}

/// The lower Cholesky factor of the symmetric positive definite `a`
/// (row-major `[n, n]`), `None` where it is not positive definite.
pub fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let dot: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            let v = a[i * n + j] - dot;
            if i == j {
                if v.is_nan() || v <= 0.0 {
                    return None;
                }
                l[i * n + i] = v.sqrt();
            } else {
                l[i * n + j] = v / l[j * n + j];
            }
        }
    }
    Some(l)
}

impl BlendValue {
    /// The value of `values`: `F` the Cholesky factor of their `M`
    /// (row-major, symmetric positive definite; [`BlendValues::start`]'s is
    /// `c P`). `mirror`: the states' signs under the plant's mirror. `None`
    /// where `M` is not positive definite.
    pub fn new(values: &BlendValues, mirror: Option<&[f64]>, compute: &Compute) -> Option<Self> {
        let n = values.state.len();
        let factor = cholesky(&values.m, n)?;
        let even = (0..n * n)
            .map(|k| match mirror {
                Some(r) => 0.5 * (1.0 + r[k / n] * r[k % n]),
                None => 1.0,
            })
            .collect();
        Some(Self {
            factor: Param::from_tensor(compute.tensor_on(factor, n, n, &compute.autodiff_device())),
            p: compute.tensor(values.p.clone(), n, n),
            state: compute.tensor(values.state.clone(), 1, n),
            even: compute.tensor(even, n, n),
            scale: values.scale,
            width: values.width,
        })
    }

    /// The constants and `M` on the host (for export).
    pub fn values(&self) -> BlendValues {
        BlendValues {
            p: to_vec(self.p.clone()),
            state: to_vec(self.state.clone()),
            scale: self.scale,
            width: self.width,
            m: to_vec(self.matrix()),
        }
    }

    /// `M = F F'`, even under the mirror.
    fn matrix(&self) -> Tensor<2> {
        let f = self.factor.val();
        f.clone().matmul(f.transpose()) * self.even.clone()
    }

    /// `2 c P e`, `2 M e`, `c q`, `m - c q`, `s` and the slope of `s`, per row.
    fn parts(&self, x: Tensor<2>) -> Parts {
        let e = x - self.state.clone();
        let pe = e.clone().matmul(self.p.clone());
        let me = e.clone().matmul(self.matrix());
        let cq = (e.clone() * pe.clone()).sum_dim(1) * self.scale;
        let m = (e * me.clone()).sum_dim(1);
        // s = c q / (c q + c q0), and ds/dx = 2 q0 P e / (q + q0)^2 =
        // c q0 / (c q + c q0)^2 2 c P e.
        let cq0 = self.width * self.scale;
        let denominator = (cq.clone() + cq0).recip();
        let s = cq.clone() * denominator.clone();
        let slope = denominator.clone() * denominator * cq0;
        Parts {
            cpe: pe * (2.0 * self.scale),
            me: me * 2.0,
            difference: m - cq.clone(),
            cq,
            s,
            slope,
        }
    }

    /// `dV/dx` with `sum (m - c q) / sum c q` over the rows (0 at the
    /// start: how far the learnt quadratic has moved from `c q`) and
    /// `sum c q / sum V`.
    pub fn gradient_and_levels(&self, x: Tensor<2>) -> (Tensor<2>, super::Levels) {
        let parts = self.parts(x);
        let cq = parts.cq.clone().sum();
        let level = parts.difference.clone().sum() / cq.clone();
        let share = cq / parts.value().sum();
        let levels = super::Levels {
            level,
            share,
            floor: None,
        };
        (parts.gradient(), levels)
    }
}

/// [`BlendValue::parts`].
struct Parts {
    cpe: Tensor<2>,
    me: Tensor<2>,
    cq: Tensor<2>,
    difference: Tensor<2>,
    s: Tensor<2>,
    /// `ds/dx = slope 2 c P e`.
    slope: Tensor<2>,
}

impl Parts {
    fn value(&self) -> Tensor<2> {
        self.cq.clone() + self.s.clone() * self.difference.clone()
    }

    /// `2 c P e (1 - s) + 2 M e s + (m - c q) ds/dx`.
    fn gradient(self) -> Tensor<2> {
        let blend = self.cpe.clone() * (self.s.clone().neg() + 1.0) + self.me * self.s;
        blend + self.cpe * (self.difference * self.slope)
    }
}

impl Approximator for BlendValue {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.parts(x).value()
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let parts = self.parts(x);
        let v = parts.value();
        (v, (parts.gradient() * xdot).sum_dim(1))
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        None
    }
}

impl ValueFunction for BlendValue {
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        self.parts(x).gradient()
    }
}

/// `[value] kind = "blend"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlendConfig {
    /// `q0`: the `q` at which the value is half `c q`, half the learnt `m`.
    #[serde(default = "default_width")]
    pub width: f64,
    /// `c`: a number, or `"calibrated"` (the default, as the prior's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<PriorScale>,
    /// `P` itself, n x n symmetric positive definite (default: solved from
    /// the linearisation).
    #[serde(rename = "P", default, skip_serializing_if = "Option::is_none")]
    pub p: Option<Vec<Vec<f64>>>,
}

/// The width of a blend that leaves it out: a tenth of the value check's
/// median `q` on the vehicle, where the cost paid is far from `c q`.
fn default_width() -> f64 {
    0.1
}

impl BlendConfig {
    /// Check the settings for a plant of `n` states.
    pub fn validate(&self, n: usize) -> Check {
        if !(self.width.is_finite() && self.width > 0.0) {
            return invalid(
                "value.width",
                format!("expected a positive q0, got {}", self.width),
            );
        }
        if let Some(p) = &self.p {
            matrix("value.P", p, n, Some(n), "n x n")?;
        }
        validate_scale("value.scale", self.scale.as_ref())
    }
}
