//! The network's input map (docs/design.md, "The network's input"): with
//! `input_scale = "state-set"` the first layer reads `(x - m) / r`, `m` the
//! state set's centre and `r` its half-range per state, so every state
//! enters on the same scale whatever its units. The map is a
//! reparameterisation of the first layer: an export folds it into `W_1` and
//! `b_1`, so exported networks read the state as it is.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use super::LayerValues;
use crate::foundation::compute::{Compute, to_vec};

/// `input_scale`: what the first layer reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputScale {
    /// The state as it is (the paper's network).
    #[default]
    None,
    /// `(x - m) / r`: the state set's box mapped to `[-1, 1]` per state.
    StateSet,
}

impl InputScale {
    /// The paper's (for `skip_serializing_if`: files that leave it out
    /// are written as they were).
    pub fn is_none(&self) -> bool {
        *self == InputScale::None
    }
}

/// The map `x -> (x - m) / r` of a network's inputs.
#[derive(Debug, Clone)]
pub struct InputMap {
    centre: Tensor<2>,
    inverse: Tensor<2>,
}

impl InputMap {
    /// The map `scale` asks for, of the state set's `bounds` (lower, upper).
    pub fn of(scale: InputScale, bounds: [&[f64]; 2], compute: &Compute) -> Option<Self> {
        match scale {
            InputScale::None => None,
            InputScale::StateSet => Some(Self::of_box(bounds[0], bounds[1], compute)),
        }
    }

    /// The map of the box `[lower, upper]` onto `[-1, 1]` per state.
    fn of_box(lower: &[f64], upper: &[f64], compute: &Compute) -> Self {
        let n = lower.len();
        let centre = lower
            .iter()
            .zip(upper)
            .map(|(l, u)| 0.5 * (l + u))
            .collect();
        let inverse = lower
            .iter()
            .zip(upper)
            .map(|(l, u)| 2.0 / (u - l))
            .collect();
        Self {
            centre: compute.tensor(centre, 1, n),
            inverse: compute.tensor(inverse, 1, n),
        }
    }

    /// `(x - m) / r`.
    pub(super) fn states(&self, x: Tensor<2>) -> Tensor<2> {
        (x - self.centre.clone()) * self.inverse.clone()
    }

    /// A tangent `xdot` (or a gradient by the mapped inputs) times `1 / r`.
    pub(super) fn scaled(&self, t: Tensor<2>) -> Tensor<2> {
        t * self.inverse.clone()
    }

    /// The first layer on the state as it is: `W_1' = diag(1/r) W_1`,
    /// `b_1' = b_1 - (m / r) W_1`.
    pub(super) fn fold(&self, first: &mut LayerValues) {
        let (centre, inverse) = (to_vec(self.centre.clone()), to_vec(self.inverse.clone()));
        let outputs = first.outputs;
        for (i, (m, k)) in centre.iter().zip(&inverse).enumerate() {
            let row = &mut first.weight[i * outputs..(i + 1) * outputs];
            for (j, w) in row.iter_mut().enumerate() {
                first.bias[j] -= m * k * *w;
                *w *= k;
            }
        }
    }
}
