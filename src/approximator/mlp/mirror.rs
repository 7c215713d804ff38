//! A mirror symmetry of a network (docs/design.md, "Symmetry"): `R` on the
//! inputs, `S` on the pre-head outputs; the network runs the rows `[x; Rx]`
//! as one pass and symmetrises them. A network that starts under a mirror
//! flipping every input starts where its mirrored sum can move.

use burn::module::Param;
use burn::tensor::Tensor;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::Mlp;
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

impl Mlp {
    /// The same network at its start, keeping the mirror of input signs `R`
    /// and output signs `S`. Where `R` flips every input and `S` keeps some
    /// output's sign, a network of an odd activation with zero biases is
    /// odd, and that output's mirrored sum `(z(x) + z(-x)) / 2` is its bias
    /// for any weights, so nothing but rounding moves it: there the hidden
    /// biases start drawn as the hidden weights are (LeCun normal from
    /// `rng`), elsewhere at zero (docs/design.md, "The default value").
    pub fn with_mirror_at_start(
        self,
        mirror: Option<(&[f64], &[f64])>,
        compute: &Compute,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let degenerate = mirror.is_some_and(|(r, s)| {
            self.activation.is_odd() && r.iter().all(|r| *r < 0.0) && s.iter().any(|s| *s > 0.0)
        });
        let network = if degenerate {
            self.with_drawn_hidden_biases(compute, rng)
        } else {
            self
        };
        network.with_mirror(mirror.map(|(r, s)| Mirror::new(r, s, compute)))
    }

    /// The same network with its hidden biases drawn as its hidden weights
    /// are, in place of zero.
    fn with_drawn_hidden_biases(mut self, compute: &Compute, rng: &mut ChaCha8Rng) -> Self {
        let device = compute.autodiff_device();
        let hidden = self.layers.len() - 1;
        for layer in &mut self.layers[..hidden] {
            let [fan_in, fan_out] = layer.weight.val().dims();
            let normal = Normal::new(0.0, (1.0 / fan_in as f64).sqrt()).expect("positive std");
            let bias = (0..fan_out).map(|_| normal.sample(rng)).collect();
            layer.bias = Param::from_tensor(compute.tensor_on(bias, 1, fan_out, &device));
        }
        self
    }
}
