//! The greedy law of a value (docs/design.md section 20). For a plant
//! affine in its inputs, `F = f(x) + B(x) u + D(x) w`, with the cost
//! `c(x) + (u - u_e)' R (u - u_e) - gamma^2 |w|^2`, the Hamiltonian is a
//! quadratic in `u` and in `w`, and its saddle point is explicit:
//!
//!     u = sat(u_e - R^-1 B(x)' dV/dx / 2),    w = sat(D(x)' dV/dx / (2 gamma^2))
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
use crate::plant::{OperatingPoint, Plant};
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

/// Which player a greedy law is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Player {
    /// `u = sat(u_e - R^-1 B' dV/dx / 2)`, minimising `H`.
    Control,
    /// `w = sat(D' dV/dx / (2 gamma^2))`, maximising it.
    Disturbance,
}

/// The greedy law of one player, its constants made once.
#[derive(Debug, Clone)]
pub struct Greedy {
    player: Player,
    /// `u_e` (zeros for the disturbance) `[1, k]`.
    centre: Tensor<2>,
    /// The map from `B' dV/dx` (or `D' dV/dx`) to the unsaturated law,
    /// `-R^-1 / 2` or `I / (2 gamma^2)`, `[k, k]` (symmetric).
    gain: Tensor<2>,
    /// The probes of the differences: `u_e + p_j e_j` (`w = p_j e_j`) per
    /// input, `p_j` the bound (1 where unbounded), `[k, 1, k]` as rows.
    probes: Vec<(Tensor<2>, f64)>,
    /// `u_e` for the other player's rows and `w = 0`, `[1, m]` and `[1, q]`.
    rest: [Tensor<2>; 2],
    /// `(s, -s)` as `[1, k]`, where bounded.
    bound: Option<(Tensor<2>, Tensor<2>)>,
    saturation: Saturation,
}

impl Greedy {
    /// The law of `player` for a plant with operating point `point` and
    /// `m` controls, `q` disturbances.
    pub fn new(
        player: Player,
        config: &GreedyConfig,
        point: &OperatingPoint,
        q: usize,
        compute: &Compute,
    ) -> Self {
        let m = point.control.len();
        let (k, centre, gain) = match player {
            Player::Control => {
                let r = nalgebra::DMatrix::from_fn(m, m, |i, j| point.r[i][j]);
                let inverse = r.try_inverse().expect("R is positive definite (validated)");
                let gain: Vec<f64> = (0..m * m)
                    .map(|ij| -0.5 * inverse[(ij / m, ij % m)])
                    .collect();
                (m, point.control.clone(), gain)
            }
            Player::Disturbance => {
                let g = 1.0 / (2.0 * point.gamma * point.gamma);
                let gain = (0..q * q)
                    .map(|ij| if ij / q == ij % q { g } else { 0.0 })
                    .collect();
                (q, vec![0.0; q], gain)
            }
        };
        let probes = (0..k)
            .map(|j| {
                let p = config.bound.as_ref().map_or(1.0, |b| b[j]);
                let mut row = centre.clone();
                row[j] += p;
                (compute.tensor(row, 1, k), p)
            })
            .collect();
        Self {
            player,
            centre: compute.tensor(centre, 1, k),
            gain: compute.tensor(gain, k, k),
            probes,
            rest: [
                compute.tensor(point.control.clone(), 1, m),
                compute.zeros(1, q),
            ],
            bound: config.bound.as_ref().map(|b| {
                (
                    compute.tensor(b.clone(), 1, k),
                    compute.tensor(b.iter().map(|v| -v).collect(), 1, k),
                )
            }),
            saturation: config.saturation,
        }
    }

    /// Which player this is.
    pub fn player(&self) -> Player {
        self.player
    }

    /// The input directions `B_j(x)` (or `D_j(x)`), `[k N, n]` stacked:
    /// `(F(x, .., probe_j, ..) - F(x, .., centre, ..)) / p_j`, one plant
    /// call on `(1 + k) N` rows.
    fn directions(&self, plant: &dyn Plant, x: &Tensor<2>) -> Tensor<2> {
        let rows = x.dims()[0];
        let k = self.probes.len();
        let expand = |t: &Tensor<2>| t.clone().expand([rows, t.dims()[1]]);
        let mine: Vec<Tensor<2>> = std::iter::once(&self.centre)
            .chain(self.probes.iter().map(|(t, _)| t))
            .map(expand)
            .collect();
        let other = expand(match self.player {
            Player::Control => &self.rest[1],
            Player::Disturbance => &self.rest[0],
        });
        let xs = Tensor::cat(vec![x.clone(); k + 1], 0);
        let mine = Tensor::cat(mine, 0);
        let other = Tensor::cat(vec![other; k + 1], 0);
        let f = match self.player {
            Player::Control => plant.dynamics(xs, mine, other),
            Player::Disturbance => plant.dynamics(xs, other, mine),
        };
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
        let rows = x.dims()[0];
        let k = self.probes.len();
        let directions = self.directions(plant, &x);
        let b = Tensor::cat(
            (0..k)
                .map(|j| (directions.clone().narrow(0, j * rows, rows) * lambda.clone()).sum_dim(1))
                .collect(),
            1,
        );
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
