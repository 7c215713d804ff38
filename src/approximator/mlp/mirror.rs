//! A mirror symmetry of a network (docs/design.md, "Symmetry"): `R` on the
//! inputs, `S` on the pre-head outputs; the network runs the rows `[x; Rx]`
//! as one pass and symmetrises them.

use burn::tensor::Tensor;

use crate::foundation::compute::{Compute, to_vec};

/// A mirror symmetry of a network: `R` on the inputs, `S` on the pre-head
/// outputs, both diagonal signs. The head then takes the symmetrised
/// `(z(x) + S z(Rx)) / 2`, so `y(Rx) = S y(x)` (for an odd head) exactly.
#[derive(Debug, Clone)]
pub struct Mirror {
    inputs: Tensor<2>,
    outputs: Tensor<2>,
}

impl Mirror {
    /// From the signs of the inputs (`R`) and the outputs (`S`).
    pub fn new(inputs: &[f64], outputs: &[f64], compute: &Compute) -> Self {
        Self {
            inputs: compute.tensor(inputs.to_vec(), 1, inputs.len()),
            outputs: compute.tensor(outputs.to_vec(), 1, outputs.len()),
        }
    }

    /// `(R, S)` on the host (for export).
    pub fn signs(&self) -> (Vec<f64>, Vec<f64>) {
        (to_vec(self.inputs.clone()), to_vec(self.outputs.clone()))
    }

    /// The rows `[x; Rx]`.
    pub(super) fn rows(&self, x: Tensor<2>) -> Tensor<2> {
        Tensor::cat(vec![x.clone(), x * self.inputs.clone()], 0)
    }

    /// `(z_top + S z_bottom) / 2` of the rows `[z(x); z(Rx)]`.
    pub(super) fn symmetrise(&self, z: Tensor<2>) -> Tensor<2> {
        let n = z.dims()[0] / 2;
        (z.clone().narrow(0, 0, n) + z.narrow(0, n, n) * self.outputs.clone()) * 0.5
    }

    /// The seed of the rows `[x; Rx]` for a seed `g` of the symmetrised output.
    pub(super) fn seed(&self, g: Tensor<2>) -> Tensor<2> {
        let half = g * 0.5;
        Tensor::cat(vec![half.clone(), half * self.outputs.clone()], 0)
    }

    /// `g(x) + g(Rx) R` from the input gradients of the rows `[x; Rx]`.
    pub(super) fn gather(&self, g: Tensor<2>) -> Tensor<2> {
        let n = g.dims()[0] / 2;
        g.clone().narrow(0, 0, n) + g.narrow(0, n, n) * self.inputs.clone()
    }
}
