//! Linear state feedback `y = x K'` (the paper's `u = theta' x`), used for the
//! control and the disturbance policy of linear plants.

use burn::module::{Module, Param};
use burn::tensor::Tensor;

use super::Approximator;
use crate::foundation::compute::{Compute, to_vec};

/// `y = x W` with `W` `[n, k]`; the gain matrix is `K = W'` (`k x n`).
#[derive(Module, Debug)]
pub struct LinearMap {
    /// `W` `[n, k]` (public, like burn's own layers).
    pub weight: Param<Tensor<2>>,
}

impl LinearMap {
    /// Every weight zero (the paper's zero initialisation).
    pub fn zeros(n: usize, outputs: usize, compute: &Compute) -> Self {
        Self::from_gains(&vec![0.0; n * outputs], n, outputs, compute)
    }

    /// From the gain matrix `K` (`outputs x n`, row-major), so `y = K x`.
    pub fn from_gains(gains: &[f64], n: usize, outputs: usize, compute: &Compute) -> Self {
        let weight = compute
            .tensor_on(gains.to_vec(), outputs, n, &compute.autodiff_device())
            .transpose();
        Self {
            weight: Param::from_tensor(weight),
        }
    }
}

impl Approximator for LinearMap {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val())
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let w = self.weight.val();
        (x.matmul(w.clone()), xdot.matmul(w))
    }

    /// The gains `K` row-major (for one output: theta itself).
    fn linear_weights(&self) -> Option<Vec<f64>> {
        Some(to_vec(self.weight.val().transpose()))
    }
}
