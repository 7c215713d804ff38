//! The greedy law of a value (docs/design.md section 20). For a plant
//! affine in its inputs, `F = f(x) + B(x) u + D(x) w`, with the cost
//! `c(x) + (u - u_e)' R (u - u_e) - gamma^2 |w|^2`, the Hamiltonian is a
//! quadratic in `u`, and its minimiser is explicit:
//!
//!     u = sat(u_e - R^-1 B(x)' dV/dx / 2)
//!
//! `sat` is the control's bound: a hard clip (the exact minimiser of `H` over
//! the box, for a diagonal `R`) or `s tanh(v / s)`, the network head's form.
//! `B(x)` comes from differences of the plant's own `F` (exact for an
//! affine plant, whatever its formulas) and `dV/dx` from the value's reverse
//! pass, so the law runs wherever the plant and the value run: in training,
//! in a rollout with autodiff (the audit's backward), and through a plant of
//! formulas.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::ValueFunction;
use crate::compute::Compute;
use crate::plant::Plant;
use crate::validate::{Check, invalid};

/// How a greedy law meets its bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Saturation {
    /// `min(max(v, -s), s)`: the exact minimiser of `H` over the box.
    #[default]
    Clip,
    /// `s tanh(v / s)`: the policy network head's form, smooth.
    Tanh,
}

impl Saturation {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            Saturation::Clip => "clip",
            Saturation::Tanh => "tanh",
        }
    }
}

/// `[policy] kind = "greedy"`: the control is the greedy law of the value,
/// with no network of its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GreedyConfig {
    /// `|u_i| <= bound_i` (absent: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound: Option<Vec<f64>>,
    /// How the bound is met.
    #[serde(default)]
    pub saturation: Saturation,
    /// Where `B` is read: at the state (default) or at the operating point.
    #[serde(default)]
    pub input: InputMatrix,
}

impl GreedyConfig {
    /// Check the settings of the `role` with `outputs` outputs.
    pub fn validate(&self, role: &str, outputs: usize) -> Check {
        if let Some(bound) = &self.bound {
            if bound.len() != outputs {
                return invalid(
                    &format!("{role}.bound"),
                    format!(
                        "expected {outputs} bounds, one per output, got {}",
                        bound.len()
                    ),
                );
            }
            if let Some(b) = bound.iter().find(|b| !(b.is_finite() && **b > 0.0)) {
                return invalid(
                    &format!("{role}.bound"),
                    format!("expected positive bounds, got {b}"),
                );
            }
        }
        Ok(())
    }
}

/// Where the law reads the input matrix `B`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum InputMatrix {
    /// `B(x)` at each state: the exact minimiser of `H`.
    #[default]
    State,
    /// `B(x_e)`, the linearisation's: the minimiser of `H` for the plant
    /// linearised in its inputs at the operating point. On the vehicle the
    /// state's `B(x)` lets steering brake (its drag `k_f slip delta / m`),
    /// and the law of an approximate value uses it to regulate the speed at
    /// the lateral motion's expense (docs/results.md, "The greedy law").
    OperatingPoint,
}

/// The greedy law of the control, its constants made once.
#[derive(Debug, Clone)]
pub struct Greedy {
    /// `u_e` `[1, m]`.
    centre: Tensor<2>,
    /// The map from `B' dV/dx` to the unsaturated law, `-R^-1 / 2`, `[m, m]`
    /// (symmetric).
    gain: Tensor<2>,
    /// The probes of the differences: `u_e + p_j e_j` per control, `p_j`
    /// the bound (1 where unbounded), `[1, m]` each.
    probes: Vec<(Tensor<2>, f64)>,
    /// `w = 0`, `[1, q]`.
    calm: Tensor<2>,
    /// `B(x_e)'` `[n, m]`, where the law reads the operating point's.
    fixed: Option<Tensor<2>>,
    /// `(s, -s)` as `[1, m]`, where bounded.
    bound: Option<(Tensor<2>, Tensor<2>)>,
    saturation: Saturation,
}

/// Why a plant has no greedy law: the explicit law is the minimiser of `H`
/// only for a plant affine in `u` with a quadratic control cost (elsewhere it
/// would be an approximation; docs/design.md section 20). Callers add what
/// asked for the law (a field, a run, a file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotAffine;

impl std::fmt::Display for NotAffine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the greedy law needs a plant affine in its inputs with a quadratic control cost (F = f(x) + B(x) u + D(x) w); this plant is not")
    }
}

impl Greedy {
    /// The law for `plant` (its operating point's `u_e` and `R`), in
    /// `compute`; [`NotAffine`] where the plant is not affine in its inputs.
    pub fn new(
        config: &GreedyConfig,
        plant: &dyn Plant,
        compute: &Compute,
    ) -> Result<Self, NotAffine> {
        if !plant.input_affine() {
            return Err(NotAffine);
        }
        let point = plant.operating_point();
        let m = point.control.len();
        let r = nalgebra::DMatrix::from_fn(m, m, |i, j| point.r[i][j]);
        let inverse = r.try_inverse().expect("R is positive definite (validated)");
        let gain: Vec<f64> = (0..m * m)
            .map(|ij| -0.5 * inverse[(ij / m, ij % m)])
            .collect();
        let probes = (0..m)
            .map(|j| {
                let p = config.bound.as_ref().map_or(1.0, |b| b[j]);
                let mut row = point.control.clone();
                row[j] += p;
                (compute.tensor(row, 1, m), p)
            })
            .collect();
        let mut greedy = Self {
            centre: compute.tensor(point.control.clone(), 1, m),
            gain: compute.tensor(gain, m, m),
            probes,
            calm: compute.zeros(1, plant.dims().q),
            fixed: None,
            bound: config.bound.as_ref().map(|b| {
                (
                    compute.tensor(b.clone(), 1, m),
                    compute.tensor(b.iter().map(|v| -v).collect(), 1, m),
                )
            }),
            saturation: config.saturation,
        };
        if config.input == InputMatrix::OperatingPoint {
            let n = point.state.len();
            let x_e = compute.tensor(point.state.clone(), 1, n);
            // Rows B_j(x_e), [m, n]: transposed, the map from dV/dx.
            greedy.fixed = Some(greedy.directions(plant, &x_e).transpose());
        }
        Ok(greedy)
    }

    /// `B(x_e)'` `[n, m]`, where the law reads the operating point's input
    /// matrix (`input = "operating-point"`): for the ONNX export.
    pub fn fixed_input(&self) -> Option<Tensor<2>> {
        self.fixed.clone()
    }

    /// The input directions `B_j(x)`, `[m N, n]` stacked: `(F(x, u_e + p_j
    /// e_j, 0) - F(x, u_e, 0)) / p_j`, one plant call on `(1 + m) N` rows.
    fn directions(&self, plant: &dyn Plant, x: &Tensor<2>) -> Tensor<2> {
        let rows = x.dims()[0];
        let m = self.probes.len();
        let expand = |t: &Tensor<2>| t.clone().expand([rows, t.dims()[1]]);
        let controls: Vec<Tensor<2>> = std::iter::once(&self.centre)
            .chain(self.probes.iter().map(|(t, _)| t))
            .map(expand)
            .collect();
        let f = plant.dynamics(
            Tensor::cat(vec![x.clone(); m + 1], 0),
            Tensor::cat(controls, 0),
            Tensor::cat(vec![expand(&self.calm); m + 1], 0),
        );
        let base = f.clone().narrow(0, 0, rows);
        let columns: Vec<Tensor<2>> = self
            .probes
            .iter()
            .enumerate()
            .map(|(j, (_, p))| {
                (f.clone().narrow(0, (j + 1) * rows, rows) - base.clone()) * (1.0 / p)
            })
            .collect();
        Tensor::cat(columns, 0)
    }

    /// The law at states `x` `[N, n]` for costates `lambda = dV/dx` `[N, n]`:
    /// `B(x)' lambda` (or `D(x)' lambda`) from the input directions.
    pub fn law_of_gradient(&self, plant: &dyn Plant, x: Tensor<2>, lambda: Tensor<2>) -> Tensor<2> {
        let b = match &self.fixed {
            Some(b_t) => lambda.matmul(b_t.clone()),
            None => {
                let rows = x.dims()[0];
                let directions = self.directions(plant, &x);
                let column = |j: usize| {
                    (directions.clone().narrow(0, j * rows, rows) * lambda.clone()).sum_dim(1)
                };
                Tensor::cat((0..self.probes.len()).map(column).collect(), 1)
            }
        };
        self.saturate(self.centre.clone() + b.matmul(self.gain.clone()))
    }

    /// The law of `value` at states `x` `[N, n]`, `dV/dx` from the value's
    /// reverse pass (on the autodiff backend composed of tensor operations,
    /// so a rollout's backward runs through it).
    pub fn law(&self, plant: &dyn Plant, value: &dyn ValueFunction, x: Tensor<2>) -> Tensor<2> {
        let lambda = value.input_gradient(x.clone());
        self.law_of_gradient(plant, x, lambda)
    }

    /// The bound applied to the unsaturated law `v` `[N, k]`.
    pub fn saturate(&self, v: Tensor<2>) -> Tensor<2> {
        let Some((upper, lower)) = &self.bound else {
            return v;
        };
        match self.saturation {
            Saturation::Tanh => (v / upper.clone()).tanh() * upper.clone(),
            Saturation::Clip => {
                let shape = v.dims();
                v.max_pair(lower.clone().expand(shape))
                    .min_pair(upper.clone().expand(shape))
            }
        }
    }
}
