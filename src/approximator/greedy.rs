//! The greedy law of a value (docs/design.md, "The greedy law"). For a plant affine in its inputs,
//! `F = f(x) + B(x) u + D(x) w`, with the cost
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
//! formulas. A plant not affine in its inputs has no explicit minimiser; there
//! the explicit law is a start, and a few projected Newton steps per control
//! minimise `H` itself over the box.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::ValueFunction;
use crate::foundation::compute::Compute;
use crate::foundation::validate::{Check, invalid};
use crate::problem::plant::Plant;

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
    /// Sweeps of projected Newton steps, one per control, that minimise `H`
    /// from the explicit law where the plant is not affine in its inputs
    /// (with `input = "state"`; unused elsewhere, where the law is exact).
    #[serde(default = "default_newton_steps")]
    pub newton_steps: usize,
}

/// Three sweeps: on the full vehicle a fourth no longer moves the law
/// (docs/design.md, "The greedy law", has the measurement).
pub fn default_newton_steps() -> usize {
    3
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
    /// The probes of the differences, per control `(u_e + p_j e_j, p_j)`:
    /// `p_j` the bound (1 where unbounded) for an affine plant, whose
    /// secant is exact; a thousandth of it for any other, differenced
    /// centrally against `u_e - p_j e_j`.
    probes: Vec<(Tensor<2>, f64)>,
    /// `u_e - p_j e_j` per control, where the differences are central.
    minus: Option<Vec<Tensor<2>>>,
    /// The Newton steps on `H`, where the plant is not affine in its inputs
    /// and the law reads `B(x)`.
    newton: Option<Newton>,
    /// `w = 0`, `[1, q]`.
    calm: Tensor<2>,
    /// `B(x_e)'` `[n, m]`, where the law reads the operating point's.
    fixed: Option<Tensor<2>>,
    /// `(s, -s)` as `[1, m]`, where bounded.
    bound: Option<(Tensor<2>, Tensor<2>)>,
    saturation: Saturation,
}

/// The projected Newton steps of a law on a plant not affine in its inputs.
#[derive(Debug, Clone)]
struct Newton {
    /// Sweeps over the controls.
    sweeps: usize,
    /// The probe of `H`'s differences per control: a twentieth of its bound
    /// (of 1 where unbounded), wide enough that f32's rounding leaves the
    /// curvature usable (tests/suite/approximator/newton.rs holds f32's law to f64's).
    probes: Vec<f64>,
}

/// Why a plant has no greedy law of the form asked for: `s tanh(v / s)` is a
/// form of the explicit law, which is the minimiser of `H` only for a plant
/// affine in `u` with a quadratic control cost; on any other plant the law
/// minimises `H` by Newton steps within a hard bound (docs/design.md, "The
/// greedy law"). Callers add
/// what asked for the law (a field, a run, a file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotAffine;

impl std::fmt::Display for NotAffine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the greedy law's tanh form needs a plant affine in its inputs with a quadratic control cost (F = f(x) + B(x) u + D(x) w); this plant is not, so its law minimises H by Newton steps within the bound: use `saturation = \"clip\"` (or `input = \"operating-point\"`)")
    }
}

impl Greedy {
    /// The law for `plant` (its operating point's `u_e` and `R`), in
    /// `compute`; [`NotAffine`] for the tanh form on a plant not affine in
    /// its inputs, where the law is the Newton steps'.
    pub fn new(
        config: &GreedyConfig,
        plant: &dyn Plant,
        compute: &Compute,
    ) -> Result<Self, NotAffine> {
        let affine = plant.input_affine();
        // Each control's scale: its bound, 1 where unbounded.
        let scale = |j: usize| config.bound.as_ref().map_or(1.0, |b| b[j]);
        let newton = (!affine && config.input == InputMatrix::State).then(|| Newton {
            sweeps: config.newton_steps,
            probes: (0..plant.dims().m).map(|j| 0.05 * scale(j)).collect(),
        });
        if newton.is_some() && config.saturation == Saturation::Tanh {
            return Err(NotAffine);
        }
        let point = plant.operating_point();
        let m = point.control.len();
        let r = nalgebra::DMatrix::from_fn(m, m, |i, j| point.r[i][j]);
        let inverse = r.try_inverse().expect("R is positive definite (validated)");
        let gain: Vec<f64> = (0..m * m)
            .map(|ij| -0.5 * inverse[(ij / m, ij % m)])
            .collect();
        let probe = |j: usize, sign: f64| {
            let p = scale(j) * if affine { 1.0 } else { 1e-3 };
            let mut row = point.control.clone();
            row[j] += sign * p;
            (compute.tensor(row, 1, m), p)
        };
        let mut greedy = Self {
            centre: compute.tensor(point.control.clone(), 1, m),
            gain: compute.tensor(gain, m, m),
            probes: (0..m).map(|j| probe(j, 1.0)).collect(),
            minus: (!affine).then(|| (0..m).map(|j| probe(j, -1.0).0).collect()),
            newton,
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
    /// e_j, 0) - F(x, u_e, 0)) / p_j` for an affine plant, one plant call on
    /// `(1 + m) N` rows; the central difference against `u_e - p_j e_j`
    /// (`2 m N` rows) for any other, the derivative at `u_e`.
    fn directions(&self, plant: &dyn Plant, x: &Tensor<2>) -> Tensor<2> {
        let rows = x.dims()[0];
        let m = self.probes.len();
        let expand = |t: &Tensor<2>| t.clone().expand([rows, t.dims()[1]]);
        let bases: Vec<&Tensor<2>> = match &self.minus {
            Some(minus) => minus.iter().collect(),
            None => vec![&self.centre],
        };
        let blocks = bases.len() + m;
        let controls: Vec<Tensor<2>> = bases
            .iter()
            .copied()
            .chain(self.probes.iter().map(|(t, _)| t))
            .map(expand)
            .collect();
        let f = plant.dynamics(
            Tensor::cat(vec![x.clone(); blocks], 0),
            Tensor::cat(controls, 0),
            Tensor::cat(vec![expand(&self.calm); blocks], 0),
        );
        let block = |b: usize| f.clone().narrow(0, b * rows, rows);
        let columns: Vec<Tensor<2>> = self
            .probes
            .iter()
            .enumerate()
            .map(|(j, (_, p))| match &self.minus {
                Some(_) => (block(m + j) - block(j)) * (0.5 / p),
                None => (block(1 + j) - block(0)) * (1.0 / p),
            })
            .collect();
        Tensor::cat(columns, 0)
    }

    /// The law at states `x` `[N, n]` for costates `lambda = dV/dx` `[N, n]`:
    /// `B(x)' lambda` (or `D(x)' lambda`) from the input directions, and on
    /// a plant not affine in its inputs the Newton steps from there.
    pub fn law_of_gradient(&self, plant: &dyn Plant, x: Tensor<2>, lambda: Tensor<2>) -> Tensor<2> {
        let b = match &self.fixed {
            Some(b_t) => lambda.clone().matmul(b_t.clone()),
            None => {
                let rows = x.dims()[0];
                let directions = self.directions(plant, &x);
                let column = |j: usize| {
                    (directions.clone().narrow(0, j * rows, rows) * lambda.clone()).sum_dim(1)
                };
                Tensor::cat((0..self.probes.len()).map(column).collect(), 1)
            }
        };
        let explicit = self.saturate(self.centre.clone() + b.matmul(self.gain.clone()));
        match &self.newton {
            Some(newton) => self.minimise(newton, plant, x, lambda, explicit),
            None => explicit,
        }
    }

    /// `H(x, u, 0) = lambda . F(x, u, 0) + l(x, u, 0)` on `k` stacked copies
    /// of the rows of `x` and `lambda` (`x_k`, `lambda_k` already stacked),
    /// `[k N, 1]`.
    fn hamiltonian(
        &self,
        plant: &dyn Plant,
        x_k: &Tensor<2>,
        lambda_k: &Tensor<2>,
        u: Tensor<2>,
    ) -> Tensor<2> {
        let rows = u.dims()[0];
        let calm = self.calm.clone().expand([rows, self.calm.dims()[1]]);
        let (f, l) = plant.terms(x_k.clone(), u, calm);
        (f * lambda_k.clone()).sum_dim(1) + l
    }

    /// Projected Newton steps on `H(x, u, 0)` from `u` (a plant not affine
    /// in its inputs): per sweep and control, `H`'s first and second
    /// differences at `u_j +- p_j` (`p_j` a twentieth of the bound), the
    /// Newton point clipped to the bound where `H` is convex there, and of
    /// it, the bound's two ends and `u_j` itself, the lowest `H` (which the
    /// next control's differences start from). So the law never has a
    /// higher `H` than the explicit one, finds the end where `H` is concave
    /// in `u_j` (the full vehicle's, where the steering's drag helps), and
    /// is the minimiser at convergence. The choice is a mask, so a backward
    /// runs through the chosen point.
    fn minimise(
        &self,
        newton: &Newton,
        plant: &dyn Plant,
        x: Tensor<2>,
        lambda: Tensor<2>,
        mut u: Tensor<2>,
    ) -> Tensor<2> {
        let m = self.probes.len();
        let stack = |t: &Tensor<2>, k: usize| Tensor::cat(vec![t.clone(); k], 0);
        let (x2, lambda2) = (stack(&x, 2), stack(&lambda, 2));
        let ends = if self.bound.is_some() { 3 } else { 1 };
        let (x_ends, lambda_ends) = (stack(&x, ends), stack(&lambda, ends));
        let rows = x.dims()[0];
        // H at the current u: the explicit law's, then each choice's.
        let mut here = self.hamiltonian(plant, &x, &lambda, u.clone());
        for _ in 0..newton.sweeps {
            for j in 0..m {
                let p = newton.probes[j];
                let with = |t: Tensor<2>| -> Tensor<2> {
                    let mut parts = Vec::with_capacity(3);
                    if j > 0 {
                        parts.push(u.clone().narrow(1, 0, j));
                    }
                    parts.push(t);
                    if j + 1 < m {
                        parts.push(u.clone().narrow(1, j + 1, m - j - 1));
                    }
                    Tensor::cat(parts, 1)
                };
                let u_j = u.clone().narrow(1, j, 1);
                let probed = Tensor::cat(vec![with(u_j.clone() - p), with(u_j.clone() + p)], 0);
                let h = self.hamiltonian(plant, &x2, &lambda2, probed);
                let (below, above) = (h.clone().narrow(0, 0, rows), h.narrow(0, rows, rows));
                let slope = (above.clone() - below.clone()) * (0.5 / p);
                let curvature = (above + below - here.clone() * 2.0) * (1.0 / (p * p));
                let convex = curvature.clone().greater_elem(0.0);
                let step = slope / curvature.clamp_min(f64::MIN_POSITIVE);
                let newton = (u_j.clone() - step).mask_where(convex.bool_not(), u_j.clone());
                let mut candidates = vec![self.clip_column(newton, j)];
                if let Some((upper, lower)) = &self.bound {
                    candidates.push(lower.clone().narrow(1, j, 1).expand([rows, 1]));
                    candidates.push(upper.clone().narrow(1, j, 1).expand([rows, 1]));
                }
                let tried = self.hamiltonian(
                    plant,
                    &x_ends,
                    &lambda_ends,
                    Tensor::cat(candidates.iter().cloned().map(&with).collect(), 0),
                );
                let (mut best, mut lowest) = (u_j, here.clone());
                for (c, candidate) in candidates.into_iter().enumerate() {
                    let h_c = tried.clone().narrow(0, c * rows, rows);
                    let better = h_c.clone().lower(lowest.clone());
                    best = best.mask_where(better.clone(), candidate);
                    lowest = lowest.mask_where(better, h_c);
                }
                u = with(best);
                here = lowest;
            }
        }
        u
    }

    /// Control `j`'s column `[N, 1]` clipped to its bound (as it is where
    /// unbounded).
    fn clip_column(&self, v: Tensor<2>, j: usize) -> Tensor<2> {
        match &self.bound {
            Some((upper, lower)) => {
                let shape = v.dims();
                v.max_pair(lower.clone().narrow(1, j, 1).expand(shape))
                    .min_pair(upper.clone().narrow(1, j, 1).expand(shape))
            }
            None => v,
        }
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
