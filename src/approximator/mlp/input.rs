//! The network's input map (docs/design.md, "The network's input"): with
//! `input_scale = "state-set"` the first layer reads `(x - m) / r`, `m` the
//! state set's centre and `r` its half-range per state, so every state
//! enters on the same scale whatever its units; with `"prior"` it reads the
//! state in the value prior's whitened coordinates, `L' (x - x_e) / sigma`
//! (`P = L L'`), where `q` is the squared length. Either is `(x - m) W`, a
//! reparameterisation of the first layer: an export folds it into `W_1` and
//! `b_1`, so exported networks read the state as it is.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::LayerValues;
use crate::approximator::{PriorValues, cholesky};
use crate::foundation::compute::{Compute, to_vec};

/// `input_scale`: what the first layer reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputScale {
    /// The state as it is (the paper's network; a policy's default).
    #[default]
    None,
    /// `(x - m) / r`: the state set's box mapped to `[-1, 1]` per state.
    StateSet,
    /// `L' (x - x_e) / sigma` with `P = L L'` the value prior's: `q` is the
    /// squared length, and `sigma` gives each coordinate unit RMS over the
    /// state set's box. The value's only, with a Riccati prior (its default
    /// there).
    Prior,
}

/// The map `x -> (x - m) W` of a network's inputs.
#[derive(Debug, Clone)]
pub struct InputMap {
    centre: Tensor<2>,
    matrix: Tensor<2>,
    /// `W'`, made once for the reverse pass of every iteration.
    transposed: Tensor<2>,
}

impl InputMap {
    /// The map `scale` asks for, of the state set's `bounds` (lower, upper)
    /// and, for `"prior"`, the value's prior (validated to be there).
    pub fn of(
        scale: InputScale,
        bounds: [&[f64]; 2],
        prior: Option<&PriorValues>,
        compute: &Compute,
    ) -> Option<Self> {
        let n = bounds[0].len();
        let (centre, matrix) = match scale {
            InputScale::None => return None,
            InputScale::StateSet => of_box(bounds),
            InputScale::Prior => of_prior(prior.expect("validated: a Riccati prior"), bounds),
        };
        let matrix = compute.tensor(matrix, n, n);
        Some(Self {
            centre: compute.tensor(centre, 1, n),
            transposed: matrix.clone().transpose(),
            matrix,
        })
    }

    /// `(x - m) W`.
    pub fn states(&self, x: Tensor<2>) -> Tensor<2> {
        (x - self.centre.clone()).matmul(self.matrix.clone())
    }

    /// A tangent `xdot` as the first layer reads it: `xdot W`.
    pub(super) fn tangent(&self, t: Tensor<2>) -> Tensor<2> {
        t.matmul(self.matrix.clone())
    }

    /// A gradient by the mapped inputs, by `x`: `g W'`.
    pub(super) fn gradient(&self, g: Tensor<2>) -> Tensor<2> {
        g.matmul(self.transposed.clone())
    }

    /// The first layer on the state as it is: `W_1' = W W_1`,
    /// `b_1' = b_1 - m W W_1`.
    pub(super) fn fold(&self, first: &mut LayerValues) {
        let (centre, matrix) = (to_vec(self.centre.clone()), to_vec(self.matrix.clone()));
        let (n, outputs) = (centre.len(), first.outputs);
        let weight: Vec<f64> = (0..n * outputs)
            .map(|at| {
                let (i, j) = (at / outputs, at % outputs);
                (0..n)
                    .map(|k| matrix[i * n + k] * first.weight[k * outputs + j])
                    .sum()
            })
            .collect();
        for (j, b) in first.bias.iter_mut().enumerate() {
            *b -= (0..n)
                .map(|i| centre[i] * weight[i * outputs + j])
                .sum::<f64>();
        }
        first.weight = weight;
    }
}

/// The box `[lower, upper]` onto `[-1, 1]` per state: `m` its centre,
/// `W = diag(1 / r)`.
fn of_box([lower, upper]: [&[f64]; 2]) -> (Vec<f64>, Vec<f64>) {
    let n = lower.len();
    let centre = lower
        .iter()
        .zip(upper)
        .map(|(l, u)| 0.5 * (l + u))
        .collect();
    let mut matrix = vec![0.0; n * n];
    for (i, (l, u)) in lower.iter().zip(upper).enumerate() {
        matrix[i * n + i] = 2.0 / (u - l);
    }
    (centre, matrix)
}

/// The prior's whitening: `m = x_e`, `W = L / sigma` with `P = L L'` (a
/// ridge of `1e-12` of `P`'s largest diagonal entry keeps a semidefinite
/// `P` factorable), and `sigma^2 = tr(P S) / n`, `S` the second moment of
/// `x - x_e` over the state set's box drawn uniformly.
fn of_prior(prior: &PriorValues, [lower, upper]: [&[f64]; 2]) -> (Vec<f64>, Vec<f64>) {
    let n = prior.state.len();
    let ridge = 1e-12 * (0..n).map(|i| prior.p[i * n + i]).fold(0.0, f64::max);
    let mut p = prior.p.clone();
    for i in 0..n {
        p[i * n + i] += ridge;
    }
    let l = cholesky(&p, n).expect("a Riccati solution is positive semidefinite");
    // S = diag(r^2 / 3) + d d', d = m - x_e.
    let half: Vec<f64> = lower
        .iter()
        .zip(upper)
        .map(|(a, b)| 0.5 * (b - a))
        .collect();
    let offset: Vec<f64> = (0..n)
        .map(|i| 0.5 * (lower[i] + upper[i]) - prior.state[i])
        .collect();
    let trace: f64 = (0..n)
        .map(|i| {
            let square = half[i] * half[i] / 3.0;
            p[i * n + i] * square
                + (0..n).map(|j| p[i * n + j] * offset[j]).sum::<f64>() * offset[i]
        })
        .sum();
    let sigma = (trace / n as f64).sqrt();
    let matrix = l.iter().map(|v| v / sigma).collect();
    (prior.state.clone(), matrix)
}
