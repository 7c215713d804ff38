//! Any plant's linearisation at its operating point, by autodiff through its
//! own tensor expressions (docs/design.md, "Linearisation"), and the check
//! that a declared mirror symmetry is one of the plant's.

use burn::tensor::Tensor;
use nalgebra::DMatrix;

use super::Plant;
use crate::foundation::compute::{Compute, to_vec};
use crate::problem::gare::{self, GareError, GareSolution, dmatrix};

/// Where a plant is linearised: `x_e`, `u_e` (with `w = 0`), and the
/// utility's quadratic weights there, `l ~ e'Qe + v'Rv - gamma^2 |w|^2` with
/// `e = x - x_e`, `v = u - u_e`.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatingPoint {
    /// `x_e`.
    pub state: Vec<f64>,
    /// `u_e`.
    pub control: Vec<f64>,
    /// `Q`, n x n.
    pub q: Vec<Vec<f64>>,
    /// `R`, m x m.
    pub r: Vec<Vec<f64>>,
    /// The disturbance's attenuation level.
    pub gamma: f64,
}

/// `edot = A e + B v + D w` around an operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// Where.
    pub point: OperatingPoint,
    /// `dF/dx`, n x n.
    pub a: DMatrix<f64>,
    /// `dF/du`, n x m.
    pub b: DMatrix<f64>,
    /// `dF/dw`, n x q.
    pub d: DMatrix<f64>,
}

impl Linearisation {
    /// The stabilising Riccati solution: of the game (with `D` and `gamma`),
    /// or without the disturbance, the plain Riccati equation (DGPI's).
    pub fn riccati(&self, game: bool) -> Result<GareSolution, GareError> {
        let d = if game {
            self.d.clone()
        } else {
            DMatrix::zeros(self.a.nrows(), 0)
        };
        gare::solve(
            &self.a,
            &self.b,
            &d,
            &dmatrix(&self.point.q),
            &dmatrix(&self.point.r),
            self.point.gamma,
        )
    }
}

/// The Jacobians of `F` at the plant's operating point, by one backward: the
/// batch holds n copies of the point, and the backward of the sum of row
/// `i`'s `F_i` gives row `i` of each Jacobian. Use an f64 `compute`.
pub fn linearise(plant: &dyn Plant, compute: &Compute) -> Linearisation {
    let point = plant.operating_point();
    let dims = plant.dims();
    let n = dims.n;
    let device = compute.autodiff_device();
    let copies = |v: &[f64]| {
        compute
            .tensor_on(v.repeat(n), n, v.len(), &device)
            .require_grad()
    };
    let (x, u, w) = (
        copies(&point.state),
        copies(&point.control),
        copies(&vec![0.0; dims.q]),
    );
    let eye: Vec<f64> = (0..n * n)
        .map(|k| if k / n == k % n { 1.0 } else { 0.0 })
        .collect();
    let selected =
        plant.dynamics(x.clone(), u.clone(), w.clone()) * compute.tensor_on(eye, n, n, &device);
    let grads = selected.sum().backward();
    let jacobian = |t: Tensor<2>, cols: usize| {
        let values = t.grad(&grads).map_or_else(|| vec![0.0; n * cols], to_vec);
        DMatrix::from_row_slice(n, cols, &values)
    };
    Linearisation {
        a: jacobian(x, n),
        b: jacobian(u, dims.m),
        d: jacobian(w, dims.q),
        point,
    }
}
