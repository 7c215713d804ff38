//! Quadratic polynomial value `V = omega' sigma(x)`, sigma the degree-2
//! monomials `x_i x_j` (`i <= j`) in the paper's eq. 30 order, so for the
//! aircraft `omega = [P11, 2P12, 2P13, P22, 2P23, P33]`.
//!
//! It is evaluated as the quadratic form `x' P(omega) x` with the symmetric `P`
//! assembled from omega by one constant matrix: the same function, but its
//! tangent (`2 x'P xdot`) and gradient (`2 P x`) are plain products.

use burn::module::{Module, Param};
use burn::tensor::Tensor;

use super::{Approximator, ValueFunction};
use crate::foundation::compute::{Compute, to_vec};

/// `V(x) = sum_{i <= j} omega_ij x_i x_j`.
#[derive(Module, Debug)]
pub struct QuadraticValue {
    /// omega, `[n (n + 1) / 2, 1]` (public, like burn's own layers).
    pub omega: Param<Tensor<2>>,
    /// Constant map from omega to `vec(P)`, `[n * n, n (n + 1) / 2]`.
    assemble: Tensor<2>,
    n: usize,
}

/// The monomial pairs `(i, j)`, `i <= j`, in eq. 30 order.
pub fn monomials(n: usize) -> Vec<(usize, usize)> {
    (0..n).flat_map(|i| (i..n).map(move |j| (i, j))).collect()
}

impl QuadraticValue {
    /// Every weight zero (the paper's zero initialisation).
    pub fn zeros(n: usize, compute: &Compute) -> Self {
        let pairs = monomials(n);
        let p = pairs.len();
        Self::from_weights(&vec![0.0; p], n, compute)
    }

    /// Given weights omega (eq. 30 order).
    pub fn from_weights(omega: &[f64], n: usize, compute: &Compute) -> Self {
        let pairs = monomials(n);
        let p = pairs.len();
        assert_eq!(omega.len(), p, "omega has n (n + 1) / 2 entries");
        let mut assemble = vec![0.0; n * n * p];
        for (k, &(i, j)) in pairs.iter().enumerate() {
            // x'Px = sum P_ij x_i x_j: omega_ij is split over P_ij and P_ji
            // (the same entry twice on the diagonal).
            assemble[(i * n + j) * p + k] += 0.5;
            assemble[(j * n + i) * p + k] += 0.5;
        }
        let omega = compute.tensor_on(omega.to_vec(), p, 1, &compute.autodiff_device());
        Self {
            omega: Param::from_tensor(omega),
            assemble: compute.tensor(assemble, n * n, p),
            n,
        }
    }

    /// The symmetric matrix `P` with `V = x'Px`, `[n, n]`.
    fn matrix(&self) -> Tensor<2> {
        self.assemble
            .clone()
            .matmul(self.omega.val())
            .reshape([self.n, self.n])
    }
}

impl Approximator for QuadraticValue {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        (x.clone().matmul(self.matrix()) * x).sum_dim(1)
    }

    fn forward_tangent(&self, x: Tensor<2>, xdot: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let xp = x.clone().matmul(self.matrix());
        let v = (xp.clone() * x).sum_dim(1);
        let vdot = (xp * xdot).sum_dim(1) * 2.0;
        (v, vdot)
    }

    fn linear_weights(&self) -> Option<Vec<f64>> {
        Some(to_vec(self.omega.val()))
    }
}

impl ValueFunction for QuadraticValue {
    fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.matrix()) * 2.0
    }
}
